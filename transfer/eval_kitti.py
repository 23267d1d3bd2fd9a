"""``python transfer/eval_kitti.py``: the nuScenes -> KITTI transfer study (the paper's table 9), the same command as
``r4dyn transfer``; the study's code is :mod:`r4dyn.transfer`. Run it with the Python the toolkit is installed in
(``.venv/bin/python transfer/eval_kitti.py --help``)."""

import sys

try:
    from r4dyn.transfer.eval_kitti import main
except ModuleNotFoundError as exc:  # another Python than the toolkit's: say so, not a traceback
    print(f"transfer/eval_kitti.py: the r4dyn toolkit is not importable by {sys.executable} ({exc}); run it with "
          "the Python it is installed in (e.g. .venv/bin/python transfer/eval_kitti.py) or use `r4dyn transfer`",
          file=sys.stderr)
    sys.exit(2)

if __name__ == "__main__":
    sys.exit(main())
