"""The run folder's provenance: which code made a run, a result file or a model card.

Every record of a measurement carries `git_state()`, so a reader can tell which commit measured
it and whether uncommitted edits were in the tree at the time (then the commit alone does not
say what ran). Git runs in the repository of this file, so the answer does not depend on the
caller's working directory; without git (an unpacked copy) the commit is "unknown".
"""

from __future__ import annotations

import subprocess
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent


def _git(args: list[str], path: str | Path | None) -> str | None:
    """Stdout of `git <args>` in `path` (default: this repository), None where git fails."""
    try:
        done = subprocess.run(["git", *args], cwd=Path(path) if path is not None else REPO,
                              capture_output=True, text=True, check=True)
    except (OSError, subprocess.CalledProcessError):
        return None
    return done.stdout.strip()


# Tracked files that only record figures (result files, evaluation records, the pages generated
# from them): an earlier command of the same series writing one changes no later figure
RECORDS = ("results/", "assets/policies/*/eval/", "assets/policies/*/MODEL_CARD.md", "README.md", "docs/")


def git_state(path: str | Path | None = None) -> dict:
    """{"git_commit": HEAD's sha or "unknown", "git_dirty": tracked files other than RECORDS differ
    from HEAD, or None where it cannot be told}. Untracked files do not count either: a stray
    notes file changes no figure."""
    commit = _git(["rev-parse", "HEAD"], path)
    if not commit:
        return {"git_commit": "unknown", "git_dirty": None}
    status = _git(["status", "--porcelain", "--untracked-files=no", "--", ".", *(f":(exclude,glob){p}" for p in
                                                                             (r + "**" if r.endswith("/") else r for r in RECORDS))], path)
    return {"git_commit": commit, "git_dirty": None if status is None else bool(status)}


def last_change(paths: list[str] | tuple[str, ...], path: str | Path | None = None) -> str | None:
    """The sha of the last commit that changed any of `paths` (relative to the repository root),
    None without git or history."""
    return _git(["log", "-1", "--format=%H", "--", *paths], path) or None


def commits_since(commit: str, paths, path: str | Path | None = None) -> list[str] | None:
    """Commits reachable from HEAD and not from `commit` that changed any of `paths`, newest first
    (a side branch merged after `commit` counts); None where git cannot tell (no git, or a commit
    it does not know)."""
    out = _git(["rev-list", f"{commit}..HEAD", "--", *paths], path)
    return None if out is None else out.split()


def file_at(rev: str, file: str, path: str | Path | None = None) -> str | None:
    """The text of `file` (relative to the repository root) at revision `rev`; None where git
    cannot show it."""
    return _git(["show", f"{rev}:{file}"], path)


def changed_files(commit: str, paths, path: str | Path | None = None) -> list[str]:
    """Which files under `paths` the commit changed, sorted; [] without git."""
    out = _git(["show", "--name-only", "--format=", commit, "--", *paths], path)
    return sorted(out.split()) if out else []
