"""Results files and the README blocks generated from them.

A result is `results/<name>.json`: {"command": how it was made, "machine": where, "result": {...}}.
The README holds `<!-- result:<name> -->` ... `<!-- /result:<name> -->`; `cli report` rewrites
what is between the markers from the JSON, so no figure is typed by hand.
"""

from __future__ import annotations

import json
import os
import platform
import re
from pathlib import Path


def write_result(path: str | Path, result: dict, command: str) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    record = {
        "command": command,
        "machine": f"{platform.machine()}, {len(os.sched_getaffinity(0))} cores, {platform.python_implementation()} {platform.python_version()}",
        "result": result,
    }
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(record, indent=2) + "\n")
    tmp.replace(path)
    return path


def render(record: dict) -> str:
    """A markdown table of the scalar entries, then the command that made them."""
    rows = [f"| {k} | {v} |" for k, v in record["result"].items() if not isinstance(v, (dict, list))]
    return "\n".join(["| key | value |", "|---|---|", *rows, "", f"From `{record['command']}` on {record['machine']}."])


def update_readme(readme: str | Path, results: str | Path) -> list[str]:
    readme, results = Path(readme), Path(results)
    text = readme.read_text()
    changed = []
    for name in re.findall(r"<!-- result:([\w-]+) -->", text):
        source = results / f"{name}.json"
        if not source.is_file():
            continue
        block = render(json.loads(source.read_text()))
        pattern = re.compile(rf"(<!-- result:{name} -->\n).*?(<!-- /result:{name} -->)", re.S)
        text = pattern.sub(lambda m: m.group(1) + block + "\n" + m.group(2), text)
        changed.append(name)
    readme.write_text(text)
    return changed
