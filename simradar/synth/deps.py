"""The optional dependencies of the synthetic world (the ``synth`` extra): one clear line when they are missing."""

from __future__ import annotations

from simradar.errors import UserError

__all__ = ["require_synth_extra"]


def require_synth_extra(command: str) -> None:
    """UserError naming the install command when open3d or trimesh cannot be imported."""
    missing = []
    for name in ("open3d", "trimesh"):
        try:
            __import__(name)
        except ImportError:
            missing.append(name)
    if missing:
        raise UserError(f"{command} needs the synth extra ({', '.join(missing)} not installed): "
                        "pip install 'r4dyn-toolkit[synth]'")
