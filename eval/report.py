"""Results files and the README blocks generated from them.

A result is `results/<name>.json`: {"command": how it was made, "git_commit", "git_dirty": which
code, "machine": where, "result": {...}}. The README holds `<!-- result:<name> -->` ...
`<!-- /result:<name> -->`; `cli report` rewrites what is between the markers from the JSON, so no
figure is typed by hand, and marks a block stale when the code it measured has changed since.
"""

from __future__ import annotations

import ast
import json
import os
import platform
import re
import shlex
import tomllib
from pathlib import Path

from learning.run_folder import REPO, changed_files, commits_since, file_at, git_state, last_change

# the code a result measures when its command cannot be read (command_code is None): a change
# here can move a figure (the search's fitness and the tables live in design/ and eval/)
CODE_PATHS = ("physics", "learning", "design", "eval")

# What a figure can depend on besides the code the command imports: the dependency pins (by the
# versions they admit: _pins_met) and the robot descriptions. What it cannot: the code that records results and their provenance.
# (and the shipped policies' weights, which commands load by default: bench train, the search)
ALWAYS = ("pyproject.toml", "assets/robots")
OUTPUTS = ("--out", "--result")  # flags whose value is what the command writes, not what it reads
# a command command_code cannot read: every code folder, the CLI and ALWAYS
FALLBACK_PATHS = CODE_PATHS + ("cli",) + ALWAYS
RECORDING = ("eval/report.py", "eval/results_page.py", "learning/run_folder.py")  # they write figures down, compute none
PACKAGES = ("physics", "learning", "design", "eval", "cli")


def command_code(command: str, repo: str | Path | None = None) -> tuple[str, ...] | None:
    """The repository paths a result's `cli <subcommand> ...` runs, sorted: cli/main.py, the
    modules imported by the subcommand's function and the cli/main.py helpers it calls, and every
    repository module those import at any depth (function bodies too), a sibling script a module
    names by file (eval/peer.py runs peer_brax.py) and the packages' __init__ files; plus ALWAYS,
    less RECORDING (whose own imports are not followed). None where `command` names no
    subcommand of the repository's cli/main.py (its COMMANDS dict), so the caller falls back on
    whole folders."""
    root = Path(repo) if repo is not None else REPO
    try:
        words = shlex.split(command)
    except ValueError:  # unbalanced quotes (commands are recorded joined by spaces)
        return None
    main = root / "cli" / "main.py"
    if len(words) < 2 or words[0] != "cli" or not main.is_file():
        return None
    tree = ast.parse(main.read_text())
    functions = {n.name: n for n in tree.body if isinstance(n, ast.FunctionDef)}
    reached = _reached(tree, words[1])
    if reached is None:
        return None
    top = [n for n in tree.body if isinstance(n, (ast.Import, ast.ImportFrom))]
    modules = _imported(top, "cli.main") + [m for f in reached for m in _imported(ast.walk(functions[f]), "cli.main")]
    files, todo = {"cli/main.py"}, [f for m in modules for f in _files(root, m)]
    dispatch = DISPATCH.get(words[1])
    while todo:
        path = todo.pop()
        if path in files:
            continue
        files.add(path)
        if path in RECORDING:
            continue  # what it imports to write figures down (a page's tables) is none of the figure's code
        source = (root / path).read_text()
        module = path[:-3].replace("/", ".")  # a package's __init__ too: level-1 imports resolve to the package
        parsed = ast.parse(source)
        nodes = _dispatched(parsed, dispatch[1], words[2]) if dispatch and path == dispatch[0] and len(words) > 2 else ast.walk(parsed)
        todo += [f for m in _imported(nodes, module) for f in _files(root, m)]
        todo += [str(p.relative_to(root)) for p in (root / path).parent.glob("*.py") if f'"{p.name}"' in source]
    return tuple(sorted((files | set(ALWAYS) | _inputs(root, words) | _default_policies(root, files)) - set(RECORDING)))


# Subcommands that pick their code by their first argument through a function of a module that
# returns {name: function}, importing each in its body (`cli ablate NAME`: eval.ablate.ablations()):
# of that function's imports only the chosen name's counts, so one ablation's edits leave the
# others' results current. subcommand -> (the module's path, the function).
DISPATCH = {"ablate": ("eval/ablate/__init__.py", "ablations")}


def _dispatched(tree: ast.Module, function: str, name: str) -> list:
    """The nodes of `tree` less the body of `function`, plus the imports in that body that bind
    what its returned dict maps `name` to; every node where the dict does not map `name`."""
    every = list(ast.walk(tree))
    body = next((n for n in tree.body if isinstance(n, ast.FunctionDef) and n.name == function), None)
    returned = [n.value for n in ast.walk(body) if isinstance(n, ast.Return) and isinstance(n.value, ast.Dict)] if body else []
    chosen = {v.id for d in returned for k, v in zip(d.keys, d.values)
              if isinstance(k, ast.Constant) and k.value == name and isinstance(v, ast.Name)}
    imports = [n for n in ast.walk(body) if isinstance(n, (ast.Import, ast.ImportFrom))] if body else []
    bound = {(a.asname or a.name) for n in imports for a in n.names}
    if not chosen or not chosen <= bound:  # a name bound otherwise (a partial, an attribute): all of it
        return every
    inside = {id(n) for n in ast.walk(body)}
    return [n for n in every if id(n) not in inside] + [n for n in imports if any((a.asname or a.name) in chosen for a in n.names)]


def _default_policies(root: Path, files: set[str]) -> set[str]:
    """The weights of every shipped policy the command's modules name by path (a default start,
    e.g. design.run's jump-pretrained): shipping another policy changes none of what it runs."""
    names = {m for f in files if f.endswith(".py") for m in re.findall(r"assets/policies/([\w.-]+)", (root / f).read_text())}
    return {f"assets/policies/{n}/{leaf}" for n in names for leaf in ("network.json", "policy.msgpack")
            if (root / "assets" / "policies" / n / leaf).is_file()}


def _inputs(root: Path, words: list[str]) -> set[str]:
    """Repository files the command reads by path (a shipped policy's weights): a file argument,
    or a directory's network.json / policy.msgpack; never what it writes (OUTPUTS, results/).
    Inputs git cannot date - outside the repository, or in untracked runs/ (a fine-tune's
    checkpoint) - are not counted: the recorded command names them."""
    out = set()
    for i, word in enumerate(words[2:], start=2):
        if words[i - 1] in OUTPUTS or word.startswith("-") or word.split("/")[0] in ("results", "runs"):
            continue
        path = (root / word).resolve()
        if not path.is_relative_to(root.resolve()):
            continue  # outside the repository: git cannot date it (the record says which path it read)
        word = str(path.relative_to(root.resolve()))
        if path.is_file():
            out.add(word)
        elif path.is_dir():
            out |= {f"{word.rstrip('/')}/{n}" for n in ("network.json", "policy.msgpack") if (path / n).is_file()}
    return out


def _reached(tree: ast.Module, subcommand: str) -> set[str] | None:
    """Names of cli/main.py's functions that `cli <subcommand>` runs: its function, those the
    module level uses (main(), its error handling; not COMMANDS' list of every subcommand), and
    every module function these name (a call, a callback passed on), at any depth; None where
    COMMANDS has no such subcommand."""
    functions = {n.name: n for n in tree.body if isinstance(n, ast.FunctionDef)}
    entry = _commands(tree).get(subcommand)
    if entry not in functions:
        return None
    named = lambda node: [n.id for n in ast.walk(node) if isinstance(n, ast.Name) and n.id in functions]  # noqa: E731
    top = [n for n in tree.body if not isinstance(n, ast.FunctionDef) and not _is_commands(n)]
    reached, todo = set(), [entry] + [name for node in top for name in named(node)]
    while todo:
        name = todo.pop()
        if name not in reached:
            reached.add(name)
            todo += named(functions[name])
    return reached


def _is_commands(node) -> bool:
    return isinstance(node, ast.Assign) and any(isinstance(t, ast.Name) and t.id == "COMMANDS" for t in node.targets)


def _main_slice(source: str | None, subcommand: str) -> str | None:
    """What of cli/main.py a subcommand runs, layout and docstrings aside: the AST of its reached
    functions and of every statement at module level that is no function (imports, COMMANDS,
    classes). None where it cannot be read."""
    if source is None:
        return None
    try:
        tree = ast.parse(source)
    except SyntaxError:
        return None
    reached = _reached(tree, subcommand)
    if reached is None:
        return None
    keep = []
    for node in tree.body:
        if isinstance(node, ast.FunctionDef) and node.name not in reached:
            continue
        if isinstance(node, (ast.FunctionDef, ast.ClassDef)) and node.body and isinstance(node.body[0], ast.Expr) \
                and isinstance(node.body[0].value, ast.Constant) and isinstance(node.body[0].value.value, str):
            node.body = node.body[1:] or [ast.Pass()]  # the docstring is help text, not behaviour
        keep.append(ast.dump(node))
    return "\n".join(keep)


def _runs_change(commit: str, paths, record: dict, repo) -> bool:
    """Whether `commit` changed what the record's command runs: any of `paths` other than
    cli/main.py and pyproject.toml; cli/main.py's part that the subcommand runs (_main_slice:
    another subcommand's edits do not count); pyproject.toml where the versions the record ran
    with no longer meet its pins (_pins_met: a new dependency or a narrower range that still
    holds them moves no figure)."""
    changed = set(changed_files(commit, paths, repo))
    if not changed or changed - {"cli/main.py", "pyproject.toml"}:
        return True  # (a merge's diff may list nothing: it counts)
    if "pyproject.toml" in changed and not _pins_met(record, file_at(f"{commit}^", "pyproject.toml", repo),
                                                      file_at(commit, "pyproject.toml", repo)):
        return True
    if "cli/main.py" not in changed:
        return False
    words = shlex.split(record["command"])
    before = _main_slice(file_at(f"{commit}^", "cli/main.py", repo), words[1])
    after = _main_slice(file_at(commit, "cli/main.py", repo), words[1])
    return before is None or after is None or before != after


def _pins_met(record: dict, before: str | None, after: str | None) -> bool:
    """Whether a pyproject.toml edit (the file's text before and after) leaves `record` as a clean
    install would run it: nothing but [project].dependencies differs (comments and layout aside),
    no requirement went or changed its extras, marker or URL, and a changed range is a STACK
    package's that admits the version the record ran with (write_result's "packages"). A new
    requirement is free: it changes no version of what ran. False where a file cannot be read."""
    from packaging.requirements import InvalidRequirement, Requirement
    from packaging.utils import canonicalize_name

    if before is None or after is None:
        return False
    try:
        old, new = tomllib.loads(before), tomllib.loads(after)
        # each side's requirements by name, taken out of its table so that the rest compares whole
        pins = [{canonicalize_name(r.name): r for r in map(Requirement, t.get("project", {}).pop("dependencies", []))}
                for t in (old, new)]
    except (TypeError, AttributeError, InvalidRequirement, tomllib.TOMLDecodeError):
        return False
    if old != new:
        return False
    ran = {canonicalize_name(k): v for k, v in (record.get("packages") or {}).items()}
    for name, was in pins[0].items():
        now = pins[1].get(name)
        if now is None or (now.extras, str(now.marker), now.url) != (was.extras, str(was.marker), was.url):
            return False
        if now.specifier != was.specifier and (name not in STACK or name not in ran
                                                or not now.specifier.contains(ran[name], prereleases=True)):
            return False
    return True


def _commands(tree: ast.Module) -> dict[str, str]:
    """cli/main.py's COMMANDS = {"name": function, ...}."""
    for node in tree.body:
        if _is_commands(node) and isinstance(node.value, ast.Dict):
            return {k.value: v.id for k, v in zip(node.value.keys, node.value.values)
                    if isinstance(k, ast.Constant) and isinstance(v, ast.Name)}
    return {}


def _imported(nodes, module: str) -> list[str]:
    """Dotted names of this repository's modules (or names in them) that the import statements
    among `nodes` load; relative imports resolved against `module`."""
    out = []
    for node in nodes:
        if isinstance(node, ast.Import):
            out += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parent = module.split(".")[: -node.level]
                base = ".".join(parent + ([base] if base else []))
            out += [base] + [f"{base}.{a.name}" for a in node.names]
    return [m for m in out if m.split(".")[0] in PACKAGES]


def _files(root: Path, dotted: str) -> list[str]:
    """The file of a dotted module name and the __init__ files of its packages (none for a name
    that is a function or class inside a module)."""
    parts = dotted.split(".")
    out = [f"{'/'.join(parts[:k])}/__init__.py" for k in range(1, len(parts) + 1)]
    out.append("/".join(parts) + ".py")
    return [p for p in out if (root / p).is_file()]




def machine() -> str:
    return f"{platform.machine()}, {len(os.sched_getaffinity(0))} cores, {platform.python_implementation()} {platform.python_version()}"


# the installed packages a figure can move with (the simulators, the learning and search stack):
# pyproject.toml pins ranges, so two clean installs a month apart can differ (mujoco 4.0.1 vs 4.1.0)
STACK = ("mujoco", "mujoco-warp", "warp-lang", "jax", "jaxlib", "flax", "optax", "numpy", "torch", "gpytorch", "botorch",
         "scipy", "yourdfpy", "trimesh")  # (the search's Sobol start and the Welch tests; the robot files)
SHOWN = {"mujoco": "MuJoCo", "mujoco-warp": "MuJoCo-Warp", "warp-lang": "Warp", "jax": "JAX"}  # in the rendered line


def package_versions() -> dict[str, str]:
    """{distribution: version} of the STACK packages installed here."""
    from importlib import metadata

    versions = {}
    for name in STACK:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            continue
    return versions


def where(record: dict) -> str:
    """The machine a record ran on, and the simulator and JAX versions where it has them
    (records written before they were are shown as they were)."""
    packages = record.get("packages") or {}
    shown = ", ".join(f"{label} {packages[name]}" for name, label in SHOWN.items() if name in packages)
    return record["machine"] + (f", {shown}" if shown else "")


def write_result(path: str | Path, result: dict, command: str, repo: str | Path | None = None,
                 git: dict | None = None) -> Path:
    """Writes the record atomically, with `git` (git_state() taken when the measurement began)
    or else the git state of `repo` now (default: this repository)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    record = {"command": command, **(git if git is not None else git_state(repo)), "machine": machine(),
              "packages": package_versions(), "result": result}
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(record, indent=2) + "\n")
    tmp.replace(path)
    return path


def render(record: dict) -> str:
    """A markdown table of the scalar entries, one table per list of rows (e.g. a size sweep),
    then the command that made them."""
    items = record["result"].items()
    lines = ["| key | value |", "|---|---|"]
    lines += [f"| {k} | {_cell(v)} |" for k, v in items if not isinstance(v, dict) and not _is_rows(v)]
    for rows in (v for _, v in items if _is_rows(v)):
        keys = list(rows[0])
        lines += ["", "| " + " | ".join(keys) + " |", "|" + "---|" * len(keys)]
        lines += ["| " + " | ".join(_cell(row.get(k)) for k in keys) + " |" for row in rows]
    return "\n".join([*lines, "", f"From `{record['command']}` at {provenance(record)} on {where(record)}."])


def provenance(record: dict) -> str:
    """"git abc1234 (clean tree)" from a record's git_commit / git_dirty; records older than the
    fields say "unknown"."""
    commit = record.get("git_commit") or "unknown"
    dirty = record.get("git_dirty")
    tree = "dirty: unknown" if dirty is None else ("dirty tree" if dirty else "clean tree")
    return f"git {commit[:7]} ({tree})"


def stale_note(record: dict, repo: str | Path | None = None) -> str | None:
    """Why a result no longer describes the code: its commit is not a descendant of the last
    commit that changed the code its command runs (`command_code`; CODE_PATHS where that cannot
    be read) in `repo`, it records no commit, or the tree was dirty. None where it is current or
    `repo` has no history to judge by."""
    paths = command_code(record.get("command", ""), repo) or FALLBACK_PATHS
    last = last_change(paths, repo)
    if last is None:
        return None
    commit = record.get("git_commit")
    if not commit or commit == "unknown":
        return (f"**Stale:** no commit recorded for this measurement; the code it runs last changed "
                f"({_where(last, paths, repo)}); re-run the command.")
    since = commits_since(commit, paths, repo)
    if since is None:
        return f"**Stale:** measured at {commit[:7]}, a commit this repository does not have; re-run the command."
    if paths is not FALLBACK_PATHS:  # cli/main.py and pyproject.toml count by the part the figure depends on
        since = [c for c in since if _runs_change(c, paths, record, repo)]
    if since:
        return (f"**Stale:** measured at {commit[:7]}, before the last change of the code it runs "
                f"({_where(since[0], paths, repo)}); re-run the command.")
    if record.get("git_dirty"):
        return (f"**Stale:** measured at {commit[:7]} with uncommitted changes in the tree, so the commit does not "
                "say what ran; re-run the command on a clean tree.")
    return None


def _where(commit: str, paths, repo) -> str:
    """"physics/sim.py, ... and N more at abc1234": what `commit` changed among `paths`, the
    modules before cli/main.py."""
    changed = changed_files(commit, paths, repo)
    shown = [p for p in changed if not p.startswith("cli/")][:3] or changed[:3]
    more = len(changed) - len(shown)
    return f"{', '.join(shown)}{f' and {more} more' if more > 0 else ''} at {commit[:7]}"


def _is_rows(value) -> bool:
    return isinstance(value, list) and bool(value) and all(isinstance(r, dict) for r in value)


def update_readme(readme: str | Path, results: str | Path, repo: str | Path | None = None) -> list[str]:
    """Rewrites every block that has a results file; a stale one (`stale_note`, judged in `repo`,
    default this repository) opens with the note, so no reader takes it for the current code's."""
    readme, results = Path(readme), Path(results)
    text = readme.read_text()
    changed = []
    for name in re.findall(r"<!-- result:([\w-]+) -->", text):
        source = results / f"{name}.json"
        if not source.is_file():
            continue
        record = json.loads(source.read_text())
        note = stale_note(record, repo)
        block = (f"{note}\n\n" if note else "") + render(record)
        pattern = re.compile(rf"(<!-- result:{name} -->\n).*?(<!-- /result:{name} -->)", re.S)
        text = pattern.sub(lambda m: m.group(1) + block + "\n" + m.group(2), text)
        changed.append(name)
    readme.write_text(text)
    return changed


def _changes(resume: dict) -> dict:
    """What a resumed part trained with otherwise, by dotted key ("train_changes": the first
    records' name, 7dc38b7, of the training settings only: keyed as "changes" keys them)."""
    if "changes" in resume:
        return resume["changes"]
    return {f"train.{k}": v for k, v in resume.get("train_changes", {}).items()}


def ship_policy(run_dir: str | Path, dest: str | Path, checkpoint_name: str = "checkpoint") -> Path:
    """Copies a run's policy (network.json + policy.msgpack, not the optimiser state) into
    `dest` and writes its model card from the run's config and metrics."""
    import shutil

    run, dest = Path(run_dir), Path(dest)
    source = run / checkpoint_name
    for name in ("network.json", "policy.msgpack"):
        if not (source / name).is_file():
            raise FileNotFoundError(f"{source / name} is missing")
    training = run_training(source)  # before any copy: `dest` may be the policy this run started from
    dest.mkdir(parents=True, exist_ok=True)
    shutil.copy2(source / "policy.msgpack", dest / "policy.msgpack")
    header = json.loads((source / "network.json").read_text())
    header["meta"]["final_learning_rate"] = training.pop("final_learning_rate")  # checkpoints older than the field
    (dest / "network.json").write_text(json.dumps(header, indent=2))
    (dest / "training.json").write_text(json.dumps(training, indent=2) + "\n")
    write_model_card(dest)
    return dest


def run_training(checkpoint: Path) -> dict:
    """What produced a run's checkpoint folder: command, iterations, env steps, wall time, the
    starting policy chain, rewards (training.json of a shipped policy)."""
    from flax import serialization

    run = checkpoint.parent
    header = json.loads((checkpoint / "network.json").read_text())
    state = serialization.msgpack_restore((checkpoint / "train_state.msgpack").read_bytes())
    config = json.loads((run / "config.json").read_text())
    iteration = int(state["iteration"])
    rows = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines() if line.strip()]
    rows = [r for r in rows if r["iteration"] <= iteration]
    per_iter = rows[0]["env_steps"] // max(rows[0]["iteration"], 1)
    # PPO rows time each iteration; a distillation's give its throughput
    seconds = sum(r["train/iteration_s"] if "train/iteration_s" in r else per_iter / r["train/steps_per_s"] for r in rows)
    distilled = config.get("teachers") or ([config["teacher"]] if "teacher" in config else None)
    return {
        "command": " ".join(["cli", *config.get("command", [])[1:]]),
        "git_commit": config.get("git_commit"),
        "git_dirty": config.get("git_dirty"),  # None for runs older than the field
        "iterations": iteration,
        "env_steps": rows[-1]["env_steps"],
        "wall_time_h": _hours(seconds / 3600),
        "machine": config.get("machine", machine()),
        "final_episode_return": rows[-1].get("train/episode_return"),
        "final_episode_length": rows[-1].get("train/episode_length"),
        "final_level_mean": rows[-1].get("env/level_mean"),
        "network": header["network"],
        # recorded when the run started (cli pretrain); runs from before the record: its --init now
        "init": config["init"] if "init" in config else init_chain(config.get("command", [])),
        # a resumed run: each later part's command and code
        "resumes": [{"command": " ".join(["cli", *r.get("command", [])[1:]]), "git_commit": r.get("git_commit"),
                     "git_dirty": r.get("git_dirty"), "from_iteration": r.get("from_iteration"),
                     **({"note": r["note"]} if r.get("note") else {}),
                     **({"changes": c} if (c := _changes(r)) else {})}
                    for r in config.get("resumes", []) if r.get("from_iteration", 0) < iteration],
        **({"distilled_from": distilled,
            # the teachers' own training (recorded at the start; older runs: their paths now)
            "teacher_chains": config.get("teacher_chains") or [init_chain(["--init", t]) for t in distilled]}
           if distilled else {}),
        "rewards": {k: v for k, v in config.get("env", {}).get("rewards", {}).items() if v},
        "final_learning_rate": float(state["learning_rate"]),
    }


# seed 000 Table 3 (REFERENCE.md): co-designed vs default structure
PAPER_TABLE3 = {"jump_distance_m": (1.00, 0.87), "jump_height_m": (0.55, 0.47)}
WALK_TARGET = {"survival_rate": 0.95, "velocity_fraction": 0.75}  # issue 3's walking target
EVAL_KEYS = ["task", "xi", "episodes", "survival_rate", "forward_velocity_mps", "command_velocity_mps",
             "success_rate", "mean_return"]


def _cell(value) -> str:
    if isinstance(value, float):
        return f"{value:.3f}" if abs(value) < 1000 else f"{value:.1f}"
    if isinstance(value, list):
        return ", ".join(f"{v:g}" for v in value)
    if isinstance(value, dict):
        return ", ".join(f"{k} {v:g} m" for k, v in value.items())
    return "" if value is None else str(value)


def _meets_walk_target(r: dict) -> bool:
    return (r["survival_rate"] >= WALK_TARGET["survival_rate"]
            and r["forward_velocity_mps"] >= WALK_TARGET["velocity_fraction"] * r["command_velocity_mps"])


def init_chain(argv: list[str]) -> dict | None:
    """The policy a run started from (`--init P`), with the training that produced it, its own
    starting policies included (walk -> jump -> climb counts all three)."""
    if "--init" not in argv:
        return None
    policy = argv[argv.index("--init") + 1]
    info = {"policy": policy}
    own, run = Path(policy) / "training.json", Path(policy).parent
    prior = None
    if own.is_file():  # a shipped policy: the command that made it (a run fine-tuned from a
        # shipped policy may replace it under the same name)
        prior = json.loads(own.read_text())
        info["command"] = prior["command"]
    elif (run / "config.json").is_file() and (run / "metrics.jsonl").is_file():  # a run's checkpoint
        prior = run_training(Path(policy))
        info["command"] = prior["command"]
    if prior is not None:
        before = prior.get("init") or {}
        info.update(env_steps=prior["env_steps"] + before.get("env_steps", 0),
                    wall_time_h=_hours(prior["wall_time_h"] + before.get("wall_time_h", 0.0)))
    return info


def _teacher_line(path: str, chain: dict | None) -> str:
    """A distillation's teacher on its card: its path and, where known, the training behind it."""
    if not chain or "env_steps" not in chain:
        return f"`{path}`"
    return (f"`{path}` ({chain['env_steps']:,} env steps, {chain['wall_time_h']} h of its own training"
            + (f"; made by `{chain['command']}`)" if chain.get("command") else ")"))


def _hours(h: float) -> float:
    """Four significant figures: a test-sized run of a second is not 0.0 h."""
    return float(f"{h:.4g}")


def _shift(record: dict) -> str:
    """", friction x0.4, latency 0.04 s" for a result measured under sim2sim shift conditions."""
    c = record["result"].get("condition") or {}
    parts = ([f"friction x{c['friction']:g}"] if c.get("friction") is not None else []) + (
        [f"latency {c['latency_s']:g} s"] if c.get("latency_s") else []) + (
        [f"terrain noise {c['terrain_noise_m']:g} m"] if c.get("terrain_noise_m") else [])
    return "".join(f", {p}" for p in parts)


def _sim2sim_lines(records: list[dict]) -> list[str]:
    """Model-card lines of eval.sim2sim results: training simulator vs native MuJoCo."""
    lines = []
    for record in records:
        r = record["result"]
        engine = r["condition"].get("engine", "warp")
        lines += ["", f"### Sim2sim: {r['task']} at xi = ({_cell(r['xi'])}), MuJoCo-Warp (training) vs {engine}"
                  f"{_shift(record)}", ""]
        if "table" in r:
            lines += [f"| {r['size_label']} | success (training sim) | success ({engine}) | drop (points) | episodes |",
                      "|---|---|---|---|---|"]
            lines += [f"| {row['size_m']:.2f} | {100 * row['success_rate_train']:.1f}% | {100 * row['success_rate']:.1f}% "
                      f"| {row['drop_points']:+.1f} | {row['episodes']} |" for row in r["table"]]
            figure = r["figure"]
            lines += ["", f"{figure}: {_cell(r.get(figure + '_train'))} (training sim), {_cell(r[figure])} ({engine}); "
                      f"measured at {provenance(record)}."]
        else:
            keys = list(r["drop_points"])
            lines += ["| | " + " | ".join(keys) + " |", "|" + "---|" * (len(keys) + 1)]
            lines += [f"| training sim | " + " | ".join(_cell(r["training_engine"][k]) for k in keys) + " |",
                      f"| {engine} | " + " | ".join(_cell(r[k]) for k in keys) + " |",
                      "| drop (points; m/s) | " + " | ".join(_cell(r["drop_points"][k]) for k in keys) + " |",
                      "", f"{r['episodes']} episodes each; measured at {provenance(record)}."]
    return lines


def solver_line(policy_dir: Path) -> str:
    """The solver settings a shipped policy trained with (its recipe's, physics.mjcf.SOLVERS)."""
    from physics.mjcf import DEFAULT_SOLVER, SOLVERS

    recipe = json.loads((policy_dir / "network.json").read_text()).get("meta", {}).get("recipe", {})
    name = recipe.get("solver", DEFAULT_SOLVER)
    o = SOLVERS[name]
    return (f"solver `{name}` ({o.solver.upper() if o.solver == 'cg' else o.solver.capitalize()}, {o.iterations} "
            f"iterations, {o.cone} cones, {o.integrator}, {o.timestep * 1e3:g} ms)")


def _soft_study_lines(policy_dir: Path, repo) -> list[str]:
    """A skill teacher's card carries the soft-stage comparison of its skill (results/ablate_soft.json)."""
    from eval.results_page import soft_table

    parents = policy_dir.resolve().parents  # <repo>/assets/policies/<name>
    root = Path(repo) if repo is not None else parents[2] if len(parents) > 2 else None
    file = root / "results" / "ablate_soft.json" if root is not None else None
    if file is None or not file.is_file():
        return []
    record = json.loads(file.read_text())
    if policy_dir.name != f"{record['result']['skill']}-teacher":
        return []
    note = stale_note(record, repo)
    return (["", "### Soft stage then hard vs hard dynamics only (`cli ablate soft`, not this policy)", ""]
            + ([note, ""] if note else []) + soft_table(record["result"])
            + ["", f"From `{record['command']}` at {provenance(record)}."])


# seed 001's bar for a distilled student (issue 14): at every size of its teacher's table within
# the first of these points of the teacher's success, and never worse than the second
STUDENT_GAP_POINTS = (10.0, 20.0)


def _same_sweep(a: dict, b: dict) -> bool:
    """Two sweep results of the same task, design, condition (the solver aside: _solver tells
    it), sizes and episodes."""
    def condition(r):
        return {k: v for k, v in (r.get("condition") or {}).items() if k != "solver"}

    return (a["task"] == b["task"] and list(a["xi"]) == list(b["xi"]) and condition(a) == condition(b)
            and [(r["size_m"], r["episodes"]) for r in a["table"]] == [(r["size_m"], r["episodes"]) for r in b["table"]])


def _solver(result: dict) -> str:
    from physics.mjcf import DEFAULT_SOLVER

    return (result.get("condition") or {}).get("solver", DEFAULT_SOLVER)


def _teacher_comparison_lines(policy_dir: Path, training: dict, sweeps: list[dict], repo) -> list[str]:
    """A distilled student's card: each of its sweeps next to its teacher's of the same task,
    design, condition, sizes and episodes (the teacher folder's eval/*.json, where that folder
    still holds the policy the student learnt from: its training command is the one recorded
    when the distillation started). A solver that differs is said, not hidden."""
    teachers = training.get("distilled_from") or []
    if not teachers:
        return []
    root = Path(repo) if repo is not None else REPO
    chains = training.get("teacher_chains") or [None] * len(teachers)
    theirs, missing = [], []
    for t, chain in zip(teachers, chains):
        folder = Path(t) if Path(t).is_absolute() else root / t
        if folder.resolve() == policy_dir.resolve():
            continue  # re-shipped under its teacher's name: its tables are its own
        if not (folder / "eval").is_dir():
            missing.append(f"`{t}` has no evaluations (or is gone)")
            continue
        now = json.loads((folder / "training.json").read_text()).get("command") if (folder / "training.json").is_file() else None
        if chain and chain.get("command") and now != chain["command"]:
            missing.append(f"`{t}` now holds another policy than the one distilled")
            continue
        theirs += [(t, json.loads(p.read_text())) for p in sorted((folder / "eval").glob("*.json"))]
    if not theirs:  # nothing to set beside its tables (a student re-shipped as its teacher: nothing to say)
        return ["", f"No teacher evaluations to compare with: {'; '.join(missing)}."] if missing else []
    lines = []
    for record in sweeps:
        r = record["result"]
        match = next(((t, m) for t, m in theirs if "table" in m["result"] and _same_sweep(m["result"], r)), None)
        lines += ["", f"### Student vs teacher: {r['task']} at xi = ({_cell(r['xi'])})", ""]
        if match is None:
            lines.append("No teacher table of the same task, design, command, sizes and episodes"
                         + (f" ({'; '.join(missing)})" if missing else "") + ".")
            continue
        t, m = match
        gaps = [100 * (a["success_rate"] - b["success_rate"]) for a, b in zip(m["result"]["table"], r["table"])]
        lines += [f"| {r['size_label']} | teacher success | student success | teacher - student (points) |", "|---|---|---|---|"]
        lines += [f"| {b['size_m']:.2f} | {100 * a['success_rate']:.1f}% | {100 * b['success_rate']:.1f}% | {g:+.1f} |"
                  for a, b, g in zip(m["result"]["table"], r["table"], gaps)]
        near, floor = STUDENT_GAP_POINTS
        worst = max(gaps)
        solvers = (f" Not the same physics: the teacher under solver `{_solver(m['result'])}`, the student under "
                   f"`{_solver(r)}`." if _solver(m["result"]) != _solver(r) else "")
        lines += ["", f"Teacher `{t}` measured at {provenance(m)}; student at {provenance(record)}.{solvers} "
                  f"Largest gap {worst:+.1f} points: within {near:g} at every size "
                  f"{'met' if worst <= near else 'unmet'}, never worse than {floor:g} {'met' if worst <= floor else 'unmet'}."]
    return lines


def write_model_card(policy_dir: str | Path, repo: str | Path | None = None) -> Path:
    """MODEL_CARD.md from training.json and every eval/*.json beside the policy; evaluations
    that are stale in `repo` (stale_note) are flagged."""
    policy_dir = Path(policy_dir)
    training = json.loads((policy_dir / "training.json").read_text())
    net = training["network"]
    lines = [
        f"# {policy_dir.name}",
        "",
        "Generated by `cli ship` / `cli report` from the run's files; do not edit by hand.",
        "",
        "## Training",
        "",
        f"- command: `{training['command']}` at {provenance(training)}",
        *(f"- resumed from iteration {r['from_iteration']}: `{r['command']}` at {provenance(r)}"
          + (f" ({r['note']})" if r.get("note") else "")
          + ("; trained on with " + ", ".join(f"{k} {a} -> {b}" for k, (a, b) in c.items()) if (c := _changes(r)) else "")
          for r in training.get("resumes", [])),
        (f"- DAgger iterations: {training['iterations']}, env steps: {training['env_steps']:,}, distilled from "
         + ", ".join(_teacher_line(t, c) for t, c in zip(training["distilled_from"], training.get("teacher_chains")
                                                         or [None] * len(training["distilled_from"])))
         if training.get("distilled_from") else
         f"- PPO iterations: {training['iterations']}, env steps: {training['env_steps']:,}"),
        f"- wall time: {training['wall_time_h']} h of training iterations on {training['machine']} (CPU, no GPU)",
    ]
    if training.get("init"):
        init = training["init"]
        lines.append(f"- started from `{init['policy']}` ({init.get('env_steps', 0):,} env steps, "
                     f"{init.get('wall_time_h')} h before this run"
                     + (f"; made by `{init['command']}`)" if init.get("command") else ")"))
    lines += [
        f"- final training episode return {training['final_episode_return']}, length {training['final_episode_length']} steps, "
        f"curriculum level {training['final_level_mean']}",
        f"- network: actor {net['actor_obs']} -> {net['actor_hidden']}, "
        f"critic {net['critic_obs']} -> {net['critic_hidden']}, GRU {net['gru_size']}",
        f"- training simulator: MuJoCo-Warp, {solver_line(policy_dir)}",
    ]
    if training.get("rewards"):
        lines.append("- reward scales (per s): " + ", ".join(f"{k} {v:g}" if not isinstance(v, bool) else f"{k} {v}"
                                                           for k, v in training["rewards"].items()))
    lines += [
        "",
        "## Evaluation (`cli eval ... --out eval/<name>.json`)",
        "",
    ]
    records = [json.loads(p.read_text()) for p in sorted((policy_dir / "eval").glob("*.json"))] if (policy_dir / "eval").is_dir() else []
    stale = [r for r in records if stale_note(r, repo) is not None]
    if stale:
        lines += [f"**Stale:** {len(stale)} of {len(records)} evaluations below were measured before the last change of "
                  "the code their command runs, with no commit recorded, or on a dirty tree "
                  "(the 'measured at' column); re-run their commands.", ""]
    sim2sim = [r for r in records if "drop_points" in r["result"] or "success_rate_train" in (r["result"].get("table") or [{}])[0]]
    plain = [r for r in records if "table" not in r["result"] and r not in sim2sim]
    sweeps = [r for r in records if "table" in r["result"] and r not in sim2sim]
    if plain:
        keys = [k for k in EVAL_KEYS if any(k in r["result"] for r in plain)]
        shifted = any(_shift(r) for r in plain)
        lines += ["| " + " | ".join([*keys, *(["shift"] if shifted else []), "measured at"]) + " |",
                  "|" + "---|" * (len(keys) + 1 + shifted)]
        lines += ["| " + " | ".join([*(_cell(r["result"].get(k)) for k in keys), *([_shift(r)[2:] or "none"] if shifted else []),
                                     provenance(r)]) + " |" for r in plain]
        walks = [r["result"] for r in plain if r["result"].get("task", "walk") == "walk" and not _shift(r)]
        if walks:
            met = sum(_meets_walk_target(r) for r in walks)
            lines += ["", f"Walking target (survival >= {WALK_TARGET['survival_rate']:.0%}, forward velocity >= "
                      f"{WALK_TARGET['velocity_fraction']:.0%} of the command): met at {met} of {len(walks)} designs "
                      f"by this checkpoint, i.e. within {training['wall_time_h']} h of training on this machine."]
    for record in sweeps:
        r = record["result"]
        # records before the "figure" field are long_jump / high_jump tables
        key = r.get("figure") or ("jump_distance_m" if r["task"] == "long_jump" else "jump_height_m")
        label = r.get("size_label") or ("gap width (m)" if r["task"] == "long_jump" else "box height (m)")
        paced = all("speed_fraction" in row for row in r["table"])  # tables since the run skill
        lines += ["", f"### {r['task']} at xi = ({_cell(r['xi'])}){_shift(record)}", "",
                  f"| {label} | success |{' survival | pace (of the command) |' if paced else ''} episodes | mean return |",
                  "|---|---|" + ("---|---|" if paced else "") + "---|---|"]
        lines += [f"| {row['size_m']:.2f} | {100 * row['success_rate']:.1f}% |"
                  + (f" {100 * row['survival_rate']:.1f}% | {100 * row['speed_fraction']:.1f}% |" if paced else "")
                  + f" {row['episodes']} | {row['mean_return']:.2f} |" for row in r["table"]]
        command = r.get("condition", {}).get("command_vx")
        at = f" at {command} m/s" if command is not None else ""
        larger = key in PAPER_TABLE3  # gaps and boxes: larger is harder; bars and slits: smaller
        paper = (f" (seed 000 Table 3: {PAPER_TABLE3[key][0]:.2f} m co-designed, {PAPER_TABLE3[key][1]:.2f} m default "
                 "structure)") if larger else ""
        if key == "hardest_terrain_level":  # run: terrain levels, not sizes in m
            figure = "none of the levels" if r[key] is None else f"**level {r[key]}**"
            lines += ["", f"hardest terrain (it and every level before it with success >= 50%){at}: {figure}; "
                      f"measured at {provenance(record)}."]
        else:
            figure = "none of the sizes" if r[key] is None else f"**{r[key]:.2f} m**"
            lines += ["", f"{key.replace('_m', '').replace('_', ' ')} ({'largest' if larger else 'smallest'} size with "
                      f"success >= 50%){at}: {figure}{paper}; measured at {provenance(record)}."]
        hardest = (max if larger or key == "hardest_terrain_level" else min)(row["size_m"] for row in r["table"])
        if r[key] and r[key] == hardest:
            lines += ["", "The hardest size of the sweep passed: the real figure may be better."]
    lines += _sim2sim_lines(sim2sim)
    lines += _teacher_comparison_lines(policy_dir, training, sweeps, repo)
    lines += _soft_study_lines(policy_dir, repo)
    if records:
        lines += ["", f"Commands: {', '.join(sorted({r['command'] for r in records}))}.",
                  f"Machine: {'; '.join(sorted({where(r) for r in records}))}."]
    else:
        lines.append("No evaluation recorded yet.")
    out = policy_dir / "MODEL_CARD.md"
    out.write_text("\n".join(lines) + "\n")
    return out
