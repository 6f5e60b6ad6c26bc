"""Mutation testing, module group by module group, each against its own tests only.

    python3 bench/mutation.py                 # every group
    python3 bench/mutation.py core session    # some groups
    python3 bench/mutation.py --list          # the groups, their modules and tests
    python3 bench/mutation.py --named         # issue 10's eight hand-made mutants
    python3 bench/mutation.py flight --quick-only --retest   # after new fast tests

mutmut (configured in pyproject.toml, [tool.mutmut]) copies the tree to a scratch directory
per group (``$MUTATION_DIR``, default /tmp/guidance-mutation/GROUP, kept between runs so
mutmut's cache re-tests only what changed), sets ``only_mutate`` and the test selection for
that group, and runs at ``nice -n 15`` with one worker (``--children`` to change): the
machine is shared. mutmut runs, for each mutant, only the selected tests that reach the
mutated function. A group with a QUICK list (fast tests, milliseconds each) runs them first
over every mutant, in GROUP-quick; only their survivors then meet the whole list (listed
equivalents excepted unless ``--check-equivalents``). mutmut keeps a verdict until the mutated
function changes: ``--retest`` tries the cached survivors again after new tests, ``--fresh``
starts over.

Score: killed (a test failed, or the mutant timed out) over all mutants, and over all but the
survivors shown equivalent in bench/mutation-equivalent.md (one ``name`` a line in its table,
with the reason). A survivor that is not listed there is a missing test. The summary goes to
stdout and, as JSON, to ``out/mutation/summary.json`` (under the repository, not committed).
Exit 1 when any group is under the 90% target.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import random
import re
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TARGET = 0.90

# group: (modules mutated, the tests that exercise them)
GROUPS: dict[str, tuple[list[str], list[str]]] = {
    "core": (["companion/core/laws.py", "companion/core/guidance.py", "companion/core/path.py"],
             ["tests/test_laws.py", "tests/test_path.py", "tests/test_laws_oracle.py",
              "tests/test_core_edges.py", "tests/test_core_mut.py", "tests/test_orbit_need.py"]),
    "session": (["companion/mavlink/session.py"],
                ["tests/test_link.py", "tests/test_session_gaps.py", "tests/test_params.py",
                 "tests/test_link_loop.py", "tests/test_safety.py",
                 "tests/test_session_mut.py"]),
    "missions": (["companion/flight/missions.py"],
                 ["tests/test_missions.py", "tests/test_mission_files_mavwp.py",
                  "tests/test_missions_gaps.py", "tests/test_missions_mut.py"]),
    "flight": ([f"companion/flight/{m}.py" for m in (
        "controller", "dispatch", "engage", "airborne", "failsafes", "plausibility",
        "shaping", "pathkeeper", "tracking", "modes", "feasibility", "adoption",
        "autopilot_params", "mission_watch")],
        ["tests/test_loop.py", "tests/test_safety.py", "tests/test_flight_gaps.py",
         "tests/test_engage.py", "tests/test_ground.py", "tests/test_link_loop.py",
         "tests/test_feasibility.py", "tests/test_autopilot_params.py",
         "tests/test_flight_mut.py", "tests/test_flight_mut_core.py", "tests/test_wakeups.py"]),
}

# Fast stages (milliseconds a test) run before the group's whole list, each over the mutants
# the stage before left alive, in a scratch directory of its own (GROUP-quick, GROUP-quick2):
# first the parts' own tests, then the core driven by frames; only the survivors of both meet
# the closed loops against the mock (seconds a mutant). Every stage's tests are in the group's
# list, so the verdict is the same as one run of the whole list.
QUICK: dict[str, list[list[str]]] = {
    "core": [["tests/test_core_mut.py", "tests/test_core_edges.py", "tests/test_path.py",
              "tests/test_orbit_need.py"]],
    "session": [["tests/test_session_mut.py", "tests/test_session_gaps.py",
                 "tests/test_link.py"]],
    "flight": [["tests/test_flight_mut.py"] + [
        f"tests/test_autopilot_params.py::test_{t}" for t in (
            "reconcile_adopts_unset_values_and_announces_each",
            "adopted_values_stay_within_the_companions_own_ranges",
            "reconcile_refuses_beyond_the_limits_with_both_values")],
        ["tests/test_flight_mut_core.py", "tests/test_wakeups.py"]],
}

# The eight hand-made mutants of issue 10 that the suite once let through: (file, original
# text, mutated text, the tests that must now fail on it). --named applies each by hand.
NAMED: list[tuple[str, str, str, str]] = [
    ("companion/core/laws.py",
     "direction = xp.where(kappa > 0.0, 1.0, -1.0)", "direction = -1.0",
     "tests/test_laws_oracle.py"),  # L1 loiter forced counter-clockwise
    ("companion/flight/missions.py",
     "MAX_JUMP_UNROLL if repeat < 0 else repeat", "repeat",
     "tests/test_missions_gaps.py"),  # an infinite DO_JUMP not unrolled
    ("companion/flight/missions.py", "return r if r != 0 else default_m",
     "return r if r != 0 else -default_m",
     "tests/test_missions_gaps.py"),  # radius-0 loiters made counter-clockwise (the radius
    # is defaulted before the sign is read, so the old `r >= 0` -> `r > 0` is equivalent)
    ("companion/core/laws.py", "ff = xp.where(c <= 0.0, 0.0, k * err.ground_speed_m_s**2 * c)",
     "ff = k * err.ground_speed_m_s**2 * c",
     "tests/test_laws_oracle.py"),  # the feed-forward's cos(e) gate removed
    ("companion/flight/plausibility.py",
     "        if reanchor:\n            self.last_ne_t = None",
     "        if reanchor:\n            pass", "tests/test_flight_gaps.py"),  # no re-anchor
    ("companion/flight/failsafes.py", "return now_s < self.wings_level_until_s",
     "return self.wings_level_until_s > -math.inf",
     "tests/test_flight_gaps.py"),  # wings level never expiring
    ("companion/mavlink/session.py",
     "if rec.mission_type != M.MAV_MISSION_TYPE_MISSION or self.expected >= 0:",
     "if rec.mission_type != M.MAV_MISSION_TYPE_MISSION:",
     "tests/test_session_gaps.py"),  # a duplicate MISSION_COUNT restarts the download
    ("companion/mavlink/session.py", "min(p.msg.confirmation + 1, 255)",
     "p.msg.confirmation", "tests/test_session_gaps.py"),  # confirmation not incremented
]


def run_named(base: Path) -> int:
    """Apply each NAMED mutant to a scratch copy and run its tests: each must fail."""
    work = base / "named"
    work.mkdir(parents=True, exist_ok=True)
    env = {**os.environ, "PYTHONPATH": str(work), "HYPOTHESIS_PROFILE": "ci"}
    sync_tree(work)
    for tests in sorted({t for *_, t in NAMED}):  # each must pass on the real code first
        r = subprocess.run([sys.executable, "-m", "pytest", "-x", "-q", "-p",
                            "no:cacheprovider", tests], cwd=work, env=env, capture_output=True,
                           text=True, check=False)
        if r.returncode != 0:
            print(f"{tests} fails without any mutant:\n{r.stdout[-2000:]}")
            return 1
    survivors = 0
    for rel, old, new, tests in NAMED:
        src = (ROOT / rel).read_text()
        if src.count(old) != 1:
            print(f"NOT FOUND {rel}: {old!r} (the code changed: update NAMED)")
            survivors += 1
            continue
        (work / rel).write_text(src.replace(old, new))
        r = subprocess.run(["nice", "-n", "15", sys.executable, "-m", "pytest", "-x", "-q",
                            "-p", "no:cacheprovider", tests], cwd=work, env=env,
                           capture_output=True, text=True, check=False)
        (work / rel).write_text(src)
        killed = r.returncode != 0
        survivors += not killed
        print(f"{'killed  ' if killed else 'SURVIVED'} {rel}: {old!r} -> {new!r} ({tests})")
    return 1 if survivors else 0


_STATUS = re.compile(r"^\s*(\S+__mutmut_\d+): (.+)$")
KILLED = {"killed", "timeout"}


def equivalents() -> dict[str, str]:
    """name -> reason, from the table in bench/mutation-equivalent.md."""
    out = {}
    path = ROOT / "bench" / "mutation-equivalent.md"
    for line in path.read_text().splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) >= 2 and "__mutmut_" in cells[0]:
            out[cells[0].strip("`")] = cells[-1]
    return out


def sync_tree(dst: Path) -> None:
    """Copy the tracked and new (not ignored) files of the work tree into dst."""
    files = subprocess.run(["git", "ls-files", "-co", "--exclude-standard"], cwd=ROOT,
                           check=True, capture_output=True, text=True).stdout.split()
    for rel in files:
        src = ROOT / rel
        if not src.is_file() or rel.startswith(("mutants/", "out/")):
            continue
        target = dst / rel
        target.parent.mkdir(parents=True, exist_ok=True)
        if not target.exists() or target.read_bytes() != src.read_bytes():
            # the copy's time is now, not the source's: mutmut re-mutates a module only when
            # it is newer than its mutants/ copy, and a tree checked out (or rebased) before
            # the last run would otherwise be tested as the old mutants
            shutil.copy(src, target)


def configure(dst: Path, modules: list[str], tests: list[str]) -> None:
    """pyproject.toml's [tool.mutmut], with this group's modules and tests."""
    text = (ROOT / "pyproject.toml").read_text()
    cfg = tomllib.loads(text)["tool"]["mutmut"]
    present = [t for t in tests if (ROOT / t.split("::")[0]).exists()]  # file or node id
    cfg["only_mutate"] = modules
    cfg["pytest_add_cli_args_test_selection"] = present
    head = text.split("[tool.mutmut]")[0]
    body = "".join(f"{k} = {json.dumps(v)}\n" for k, v in cfg.items())
    (dst / "pyproject.toml").write_text(head + "[tool.mutmut]\n" + body)


def results(work: Path, env: dict[str, str]) -> dict[str, str]:
    res = subprocess.run([sys.executable, "-m", "mutmut", "results", "--all", "true"],
                         cwd=work, env=env, capture_output=True, text=True, check=False)
    out = {}
    for line in res.stdout.splitlines():
        m = _STATUS.match(line)
        if m:
            out[m.group(1)] = m.group(2).strip()
    return out


def run_group(name: str, children: int, base: Path, sample: int = 0,
              fresh: bool = False, quick_only: bool = False, retest: bool = False,
              check_equivalents: bool = False) -> dict[str, str]:
    """mutmut's verdict on every mutant of the group, or, with ``sample``, on that many drawn
    at random (seed 10) from the mutants a previous run generated. mutmut keeps a verdict
    until the mutated function changes, even when the tests change: ``fresh`` starts over.
    With QUICK stages the fast tests go first and each next stage (the whole list last) sees
    only the survivors of the one before (``quick_only``: stop before the whole list), except
    those listed as equivalent for the whole list (no test can kill them;
    ``check_equivalents`` tries it on them too). ``retest``: the survivors mutmut has cached
    meet the (new) tests again (the first stage's; a later stage keeps the kills it cached
    and tests the rest)."""
    modules, tests = GROUPS[name]
    stages = QUICK.get(name, [])
    if not stages:
        return run_stage(base / name, modules, tests, children, sample, fresh, retest=retest)
    verdict = run_stage(base / f"{name}-quick", modules, stages[0], children, sample, fresh,
                        retest=retest)
    skip = set() if check_equivalents else set(equivalents())
    later = [(base / f"{name}-quick{k + 2}", t) for k, t in enumerate(stages[1:])]
    if not quick_only:
        later.append((base / name, tests))
    for k, (work, stage_tests) in enumerate(later):
        left = sorted(m for m, v in verdict.items() if v not in KILLED
                      and not (k == len(later) - 1 and not quick_only and m in skip))
        if not left:
            break
        verdict.update(run_stage(work, modules, stage_tests, children, fresh=fresh,
                                 names=left, fresh_stats=retest))
    return verdict


def run_stage(work: Path, modules: list[str], tests: list[str], children: int,
              sample: int = 0, fresh: bool = False, names: list[str] | None = None,
              retest: bool = False, fresh_stats: bool = False) -> dict[str, str]:
    """One mutmut run in ``work``: every mutant (mutmut's cache keeps verdicts), ``sample``
    of them, or exactly ``names`` (re-tested whatever the cache says); ``retest``: every
    mutant not yet generated or tested, then the cached survivors again. ``retest`` and
    ``fresh_stats`` also drop mutmut's map of which tests reach which function: mutmut 3.8
    keeps it for the tests it knows, so a function new since the map (or a test newly
    reaching an old one) would meet none of them and survive untested."""
    # mutmut mutates a file only when its copy under mutants/ is stale: a module that joins
    # the list would stay unmutated (copied plain before), so a new list starts over
    listed = work / "mutated-modules.json"
    if fresh or not listed.exists() or json.loads(listed.read_text()) != modules:
        shutil.rmtree(work / "mutants", ignore_errors=True)
    work.mkdir(parents=True, exist_ok=True)
    if retest or fresh_stats:
        (work / "mutants" / "mutmut-stats.json").unlink(missing_ok=True)
    listed.write_text(json.dumps(modules))
    sync_tree(work)
    configure(work, modules, tests)
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env["HYPOTHESIS_PROFILE"] = "mutation"  # 40 derandomised examples (tests/conftest.py)
    requested = names = list(names or [])
    if names and (work / "mutants").exists() and not retest:  # this stage's kills stand
        cached = results(work, env)
        names = [m for m in names if cached.get(m) not in KILLED]
        if not names:
            return {m: cached[m] for m in requested if m in cached}
    if sample:
        everything = sorted(results(work, env))
        names = random.Random(10).sample(everything, min(sample, len(everything)))
    with open(work / "mutmut-run.log", "w") as log:
        subprocess.run(["nice", "-n", "15", sys.executable, "-m", "mutmut", "run",
                        "--max-children", str(children), *names], cwd=work, env=env,
                       stdout=log, stderr=subprocess.STDOUT, check=False)
        again = [k for k, v in results(work, env).items() if v not in KILLED]
        if retest and not names and again:
            subprocess.run(["nice", "-n", "15", sys.executable, "-m", "mutmut", "run",
                            "--max-children", str(children), *again], cwd=work, env=env,
                           stdout=log, stderr=subprocess.STDOUT, check=False)
    out = results(work, env)
    names = requested or names
    return {k: out[k] for k in names if k in out} if names else out  # renamed: gone


def summarise(name: str, status: dict[str, str], equiv: dict[str, str]) -> dict[str, object]:
    total = len(status)
    killed = sum(1 for s in status.values() if s in KILLED)
    survivors = sorted(k for k, s in status.items() if s not in KILLED)
    listed = [k for k in survivors if k in equiv]
    missing = [k for k in survivors if k not in equiv]
    denom = total - len(listed)
    p, z = (killed / total if total else 0.0), 1.96  # Wilson 95% interval (for a sample)
    half = z * math.sqrt(p * (1 - p) / total + z * z / (4 * total * total)) if total else 0.0
    centre = (p + z * z / (2 * total)) / (1 + z * z / total) if total else 0.0
    return {"group": name, "mutants": total, "killed": killed,
            "ci95": [round(centre - half / (1 + z * z / total), 3),
                     round(centre + half / (1 + z * z / total), 3)] if total else None,
            "equivalent": len(listed), "score": killed / total if total else 0.0,
            "score_without_equivalent": killed / denom if denom else 0.0,
            "modules": per_module(status, equiv),
            "unexplained_survivors": {k: status[k] for k in missing}}


def per_module(status: dict[str, str], equiv: dict[str, str]) -> dict[str, list[int]]:
    """module: [killed, mutants, listed equivalent] (module: the name before ``.x_``)."""
    out: dict[str, list[int]] = {}
    for k, s in status.items():
        row = out.setdefault(k.split(".x")[0], [0, 0, 0])
        row[0] += s in KILLED
        row[1] += 1
        row[2] += s not in KILLED and k in equiv
    return dict(sorted(out.items()))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("groups", nargs="*", default=[], help=f"of {', '.join(GROUPS)}")
    ap.add_argument("--children", type=int, default=1)
    ap.add_argument("--sample", type=int, default=0,
                    help="test N mutants drawn at random (seed 10) of those a run generated")
    ap.add_argument("--list", action="store_true")
    ap.add_argument("--fresh", action="store_true",
                    help="forget mutmut's cached verdicts (they survive changes to the tests)")
    ap.add_argument("--check-equivalents", action="store_true",
                    help="run the whole test list on the listed equivalents too")
    ap.add_argument("--retest", action="store_true",
                    help="test mutmut's cached survivors again (after new tests)")
    ap.add_argument("--quick-only", action="store_true",
                    help="stop after the group's fast tests (QUICK): a first look")
    ap.add_argument("--named", action="store_true",
                    help="apply issue 10's eight hand-made mutants, each must be killed")
    args = ap.parse_args(argv)
    if args.list:
        for g, (mods, tests) in GROUPS.items():
            print(f"{g}: {' '.join(mods)}\n    tests: {' '.join(tests)}")
        return 0
    unknown = [g for g in args.groups if g not in GROUPS]
    if unknown:
        ap.error(f"unknown group(s) {unknown}: choose from {list(GROUPS)}")
    base = Path(os.environ.get("MUTATION_DIR", "/tmp/guidance-mutation"))
    if args.named:
        return run_named(base)
    equiv = equivalents()
    results = []
    for g in args.groups or list(GROUPS):
        s = summarise(g, run_group(g, args.children, base, args.sample, args.fresh,
                                       args.quick_only, args.retest,
                                       args.check_equivalents), equiv)
        results.append(s)
        print(f"{g:9s} {s['killed']}/{s['mutants']} killed ({100 * s['score']:.1f}%), "
              f"95% CI {s['ci95']}, {s['equivalent']} equivalent: "
              f"{100 * s['score_without_equivalent']:.1f}% of the rest; unexplained "
              f"survivors: {len(s['unexplained_survivors'])}")
        for mod, (k, n, e) in s["modules"].items():  # type: ignore[attr-defined]
            print(f"    {mod:40s} {k}/{n} killed ({100 * k / n:.1f}%), {e} equivalent")
        for k, v in s["unexplained_survivors"].items():
            print(f"    {k}: {v}")
    total = sum(int(s["mutants"]) for s in results)
    killed = sum(int(s["killed"]) for s in results)
    print(f"all      {killed}/{total} killed ({100 * killed / max(total, 1):.1f}%)")
    out = ROOT / "out" / "mutation"
    out.mkdir(parents=True, exist_ok=True)
    (out / "summary.json").write_text(json.dumps(results, indent=2) + "\n")
    return 0 if all(float(s["score"]) >= TARGET for s in results) else 1


if __name__ == "__main__":
    sys.exit(main())
