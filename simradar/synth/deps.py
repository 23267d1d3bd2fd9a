"""The optional dependencies of the synthetic world (the ``synth`` extra): one clear line when they are missing or
installed but broken (open3d's wheel links libusb-1.0 and, for its renderer, libGL; a missing system library is an
ImportError that reinstalling the package does not fix)."""

from __future__ import annotations

import importlib
import re

from simradar.errors import UserError

__all__ = ["require_synth_extra", "system_package_for"]

#: Shared libraries open3d's wheel loads, and the Debian / Ubuntu packages that provide them.
SYSTEM_PACKAGES = {"libusb-1.0.so": "libusb-1.0-0", "libGL.so": "libgl1", "libEGL.so": "libegl1",
                   "libgomp.so": "libgomp1", "libX11.so": "libx11-6"}


def system_package_for(message: str) -> str | None:
    """The apt package of the shared library an ImportError's message names as missing (None: not one we know)."""
    m = re.search(r"(lib[\w.+-]+?\.so)(?:\.[\d.]+)?: cannot open shared object file", message)
    if m is None:
        return None
    return next((pkg for lib, pkg in SYSTEM_PACKAGES.items() if m.group(1).startswith(lib.split(".so")[0])), None)


def require_synth_extra(command: str) -> None:
    """UserError naming the install command when open3d or trimesh is not installed, or the loader's own message and
    the system package to install when one is installed but cannot load (a missing shared library)."""
    missing = []
    for name in ("open3d", "trimesh"):
        try:
            importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name != name:  # the package is there; something it imports is not
                raise UserError(f"{command}: {name} is installed but cannot be imported ({exc})") from None
            missing.append(name)
        except ImportError as exc:  # installed, but its compiled part cannot load
            first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            pkg = system_package_for(first)
            fix = (f"install the system package: apt-get install {pkg}" if pkg is not None
                   else "a system library it needs is missing or broken")
            raise UserError(f"{command}: {name} is installed but does not load ({first}); {fix}") from None
    if missing:
        raise UserError(f"{command} needs the synth extra ({', '.join(missing)} not installed): "
                        "pip install 'r4dyn-toolkit[synth]'")
