"""What a report says about the machine that ran it: CPU/GPU line, the checkout's commit, a speed reference."""

from __future__ import annotations

import os
import platform
import time
from pathlib import Path


def device_line() -> str:
    import torch

    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    gpu = torch.cuda.get_device_name(0) if torch.cuda.is_available() else "no GPU"
    return (f"{cpu}, {os.cpu_count()} cores visible, torch {torch.__version__} ({torch.get_num_threads()} threads), "
            f"{gpu}, Python {platform.python_version()}")


def git_commit(start: Path | None = None) -> str:
    """The HEAD commit (short) of the git checkout holding ``start`` (default: this package's checkout, an editable
    install's repository), read from the .git files ('unknown' outside a git checkout)."""
    here = Path(start or __file__).resolve()
    git = next((d / ".git" for d in (here, *here.parents) if (d / ".git").exists()), None)
    if git is None:
        return "unknown"
    try:
        if git.is_file():  # a worktree: "gitdir: PATH"
            git = Path(git.read_text().split(":", 1)[1].strip())
        head = (git / "HEAD").read_text().strip()
        if head.startswith("ref: "):
            ref = head[5:]
            common = Path((git / "commondir").read_text().strip()) if (git / "commondir").is_file() else None
            roots = [git] + ([git / common if not common.is_absolute() else common] if common else [])
            for root in roots:
                if (root / ref).is_file():
                    return (root / ref).read_text().strip()[:7]
                packed = root / "packed-refs"
                if packed.is_file():
                    for line in packed.read_text().splitlines():
                        if line.endswith(" " + ref):
                            return line.split()[0][:7]
            return "unknown"
        return head[:7]
    except (OSError, IndexError):
        return "unknown"


def speed_reference() -> float:
    """Seconds of a fixed 3 M-step Python loop now (this VM's speed varies several-fold between days)."""
    t = time.perf_counter()
    x = 0
    for i in range(3_000_000):
        x += i & 7
    return time.perf_counter() - t
