"""simradar: LiDAR to automotive-radar simulation in the nuScenes radar format.

The library entry points (the command-line tools are thin parsers over them):

- :func:`simradar.convert_kitti` (``simradar kitti``) and :func:`simradar.convert_nuscenes` (``simradar nuscenes``):
  whole datasets, resumable, sharded, with workers, returning a :class:`simradar.convert.Summary`;
- :func:`simradar.simulate`: one LiDAR sweep to one radar sweep (:mod:`simradar.pipeline`);
- :class:`simradar.SimConfig`: every parameter of the model; :class:`simradar.UserError`: bad input (one line).
"""

__version__ = "0.1.0"

__all__ = ["SimConfig", "UserError", "__version__", "convert_kitti", "convert_nuscenes", "simulate"]

_LAZY = {"convert_kitti": "simradar.convert", "convert_nuscenes": "simradar.convert", "simulate": "simradar.pipeline",
         "SimConfig": "simradar.config", "UserError": "simradar.errors"}


def __getattr__(name: str):
    # lazy: `import simradar` stays cheap (the CLI imports what a command needs)
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'simradar' has no attribute {name!r}")
