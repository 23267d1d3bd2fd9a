"""Stamped, resumable stages of a study: the work folder and report file checked up front, one stamp per finished
stage holding the plan, sittings that end a call at a stage or training step boundary."""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
import time
from collections.abc import Iterable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from r4dyn.study.machine import git_commit
from simradar.errors import UserError, os_error_line
from simradar.io.atomic import atomic_write_text, check_output_dir


def user_exit(message: str) -> SystemExit:
    """The exit of a study on a bad path, option or missing input: ``message`` as one line on stderr, exit code 2
    (as the packages' commands and argparse); ``raise user_exit(...)``."""
    print(message, file=sys.stderr, flush=True)
    return SystemExit(2)


def log(msg: str) -> None:
    print(f"[study] {msg}", file=sys.stderr, flush=True)


def work_folder(path: str | Path, tool: str) -> Path:
    """``path`` as the work folder (made when missing), checked before any stage runs: one line when it cannot be
    one (SystemExit), not a traceback hours later."""

    p = Path(path)
    try:
        check_output_dir(p)
        p.mkdir(parents=True, exist_ok=True)
    except (UserError, OSError) as exc:
        raise user_exit(f"{tool}: {os_error_line(exc) or exc} (--out names the work folder)") from None
    return p


def report_file(path: str | Path, tool: str) -> Path:
    """``path`` as the report file, checked up front (its folder is made when missing): written last, so a bad path
    would otherwise fail only after every stage ran."""
    p = Path(path)
    if p.is_dir():
        raise user_exit(f"{tool}: {p}: is a directory (--report names the report file)")
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise user_exit(f"{tool}: {p.parent}: cannot make the report's folder ({exc.strerror or exc})") from None
    return p


def check_device(ap: argparse.ArgumentParser, device: str) -> None:
    """``device`` must be cpu, cuda or cuda:N (argparse's one-line usage error otherwise)."""
    import re

    if not re.fullmatch(r"cpu|cuda(:\d+)?", device):
        ap.error(f"--device must be cpu, cuda or cuda:N, got {device!r}")


class SittingOver(Exception):
    """The sitting's time ran out before ``stage`` (or in it, at training step ``step``); a rerun resumes there."""

    def __init__(self, stage: str, step: int | None = None, total: int | None = None) -> None:
        super().__init__(stage)
        self.stage, self.step, self.total = stage, step, total

    def where(self) -> str:
        return self.stage + (f" at step {self.step} of {self.total}" if self.step is not None else "")


@dataclass(frozen=True)
class Sitting:
    """A call's time budget: ``deadline`` on :func:`time.monotonic` (None: no limit)."""

    deadline: float | None = None

    @classmethod
    def of_minutes(cls, minutes: float | None) -> Sitting:
        return cls(None if minutes is None else time.monotonic() + 60.0 * minutes)

    def left_s(self) -> float | None:
        return None if self.deadline is None else max(0.0, self.deadline - time.monotonic())

    def check(self, stage: str) -> None:
        """SittingOver when the time is up (a stage not yet begun is left to the next sitting)."""
        if self.left_s() == 0.0:
            raise SittingOver(stage)


#: A sitting without a time limit (the default of every stage).
NO_LIMIT = Sitting()


class Stamps:
    """Done-marks of the stages, each holding the plan fingerprint (a rerun with another plan is refused)."""

    def __init__(self, work: Path, plan: Any, redo: bool, context: dict | None = None) -> None:
        self.dir = work / "stamps"
        self.plan = asdict(plan) | ({"context": context} if context else {})  # context: e.g. the dataroot read
        self.fingerprint = hashlib.sha1(json.dumps(self.plan, sort_keys=True).encode()).hexdigest()[:12]
        self.redo = redo
        self.dir.mkdir(parents=True, exist_ok=True)
        for p in self.dir.glob("*.json"):
            doc = json.loads(p.read_text())
            if doc.get("fingerprint") != self.fingerprint and not redo:
                other = doc.get("plan", {}).get("name")
                raise user_exit(f"study: {work} holds a run of another plan or data ({p.name}: plan {other}); "
                                 "pass --redo to start over there, or choose another --out")

    def done(self, stage: str) -> dict | None:
        p = self.dir / f"{stage}.json"
        if self.redo or not p.is_file():
            return None
        return json.loads(p.read_text())

    def mark(self, stage: str, seconds: float, **extra: Any) -> None:
        doc = {"fingerprint": self.fingerprint, "plan": self.plan, "seconds": seconds, "commit": git_commit(),
               **extra}
        atomic_write_text(self.dir / f"{stage}.json", json.dumps(doc, indent=1) + "\n")

    def commits(self, stages: Iterable[str]) -> dict[str, list[str]]:
        """Commit -> those of ``stages`` whose done-mark names it, in the order given (unmarked stages are left out;
        read from the files, also under ``redo``: a report names the marks its stages left)."""
        out: dict[str, list[str]] = {}
        for stage in stages:
            p = self.dir / f"{stage}.json"
            if p.is_file():
                out.setdefault(str(json.loads(p.read_text()).get("commit", "?")), []).append(stage)
        return out


def timed(stamps: Stamps, stage: str, fn, durations: dict[str, tuple[float, bool]],
          sitting: Sitting = NO_LIMIT) -> Any:
    """``fn()``'s extra stamp fields for ``stage``: run and stamped, or read from the stamp of an earlier call.
    A stage is not split: it starts only while the sitting has time left, and then runs to its end."""
    prev = stamps.done(stage)
    if prev is not None:
        durations[stage] = (float(prev["seconds"]), True)
        return prev
    sitting.check(stage)
    log(f"{stage} ...")
    t0 = time.perf_counter()
    extra = fn() or {}
    dt = time.perf_counter() - t0
    stamps.mark(stage, dt, **extra)
    durations[stage] = (dt, False)
    log(f"{stage}: {dt:.0f} s")
    return stamps.done(stage) or extra
