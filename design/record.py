"""The search record: one JSON line per finished evaluation, appended and fsynced at once.

Each entry holds at least its index, its design "xi" (a vector of the search's space: leg
scales, or a modular-leg policy's genes, design.search) and its fitness.

A killed search loses at most the evaluation in flight; rerunning the same command reads the
record and continues. A corrupt line stops the search with its line number and leaves the file
as it is (nothing already saved is lost).
"""

from __future__ import annotations

import json
import os
from pathlib import Path

REQUIRED = ("index", "xi", "fitness")


class RecordError(ValueError):
    """The record cannot be read back."""


def load(path: str | Path) -> list[dict]:
    path = Path(path)
    if not path.exists():
        return []
    text = path.read_text()
    lines = text.splitlines()
    entries = []
    for number, line in enumerate(lines, start=1):
        if not line.strip():
            continue
        try:
            entry = json.loads(line)
        except json.JSONDecodeError as err:
            if number == len(lines) and not text.endswith("\n"):
                break  # a write cut short by a kill: that evaluation was still in flight
            raise RecordError(f"{path} line {number} is corrupt ({err.msg}); fix or remove that line to resume") from None
        missing = [k for k in REQUIRED if k not in entry]
        if missing:
            raise RecordError(f"{path} line {number} lacks {missing}; fix or remove that line to resume")
        entries.append(entry)
    indices = [e["index"] for e in entries]
    if len(set(indices)) != len(indices):
        raise RecordError(f"{path} records an evaluation twice (indices {sorted(indices)})")
    return entries


def append(path: str | Path, entry: dict) -> None:
    missing = [k for k in REQUIRED if k not in entry]
    if missing:
        raise RecordError(f"entry lacks {missing}")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    line = json.dumps(entry) + "\n"
    if path.exists():
        text = path.read_text()
        if text and not text.endswith("\n"):  # drop the cut-short line of a killed run
            kept = text[: text.rfind("\n") + 1]
            tmp = path.with_suffix(".tmp")
            tmp.write_text(kept)
            tmp.replace(path)
    with open(path, "a") as f:
        f.write(line)
        f.flush()
        os.fsync(f.fileno())
