"""``companion reproduce-paper``: every scenario in configs/scenarios/ with every law ->
report.md (one table, figures in the spirit of the paper's Figs. 2-4, an honest comparison)
and results.json (every run's metrics with scenario, direction, d_b_m, wind_m_s,
bank_limit_deg). The paper flies its circles (S2, S3) counter-clockwise only; each is also
flown mirrored (east negated: the circle clockwise, the start, its heading and the wind
mirrored with it), so the report can state how far each law depends on the direction."""

from __future__ import annotations

import json
import math
import os
from collections.abc import Iterator
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from pathlib import Path
from typing import Any

from companion.app.progress import Progress
from companion.core.errors import InputError
from companion.core.laws import LAW_NAMES
from companion.core.path import Line, Mission, Orbit, Segment
from companion.sim.dynamics import WindParams
from companion.sim.scenario import Scenario, load_scenario
from companion.sim.simulate import SimResult, run_scenario


def default_scenario_dir() -> Path:
    """configs/scenarios under the working directory, else beside the package (a checkout)."""
    here = Path("configs/scenarios")
    if here.is_dir():
        return here
    return Path(__file__).resolve().parent.parent / "configs" / "scenarios"

TABLE_KEYS = ("max_abs_ys_m", "settle_time_s", "steady_max_abs_ys_m", "steady_mean_ys_m",
              "steady_rms_ys_m", "overshoot_m", "max_abs_bank_deg")


def find_scenarios(directory: Path) -> list[Scenario]:
    files = sorted(directory.glob("*.toml"))
    if not files:
        raise InputError(f"{directory}: no scenario files (*.toml)")
    scs = [load_scenario(f) for f in files]
    paper = [s for s in scs if s.paper]
    return paper + [mirrored(s) for s in paper if s.paper in ("S2", "S3")]


def mirrored(sc: Scenario) -> Scenario:
    """The scenario reflected in the north axis (east -> -east): an orbit's direction
    reverses, the start, its heading and the wind's direction mirror with it, so a law with
    no preferred side flies it with the same |ys|. Named <name>_cw for a ccw original."""
    def flip(seg: Segment) -> Segment:
        if isinstance(seg, Orbit):
            return Orbit(seg.centre_n_m, -seg.centre_e_m, seg.radius_m, not seg.clockwise)
        return Line(seg.n1_m, -seg.e1_m, seg.n2_m, -seg.e2_m, seg.acceptance_radius_m)

    w = sc.wind
    return replace(
        sc, name=f"{sc.name}_mirrored", mission=Mission(tuple(flip(x) for x in
                                                               sc.mission.segments)),
        start_east_m=-sc.start_east_m, start_heading_rad=-sc.start_heading_rad,
        wind=WindParams(w.speed_m_s, -w.from_rad, w.gust_sigma_m_s, w.gust_tau_s))


def direction(sc: Scenario) -> str:
    """"cw"/"ccw" of the first orbit, "" for a mission without one."""
    for seg in sc.mission.segments:
        if isinstance(seg, Orbit):
            return "cw" if seg.clockwise else "ccw"
    return ""


def _fly(job: tuple[Scenario, str]) -> SimResult:
    sc, law = job
    return run_scenario(sc, sc.law(law))


def run_all(scenarios: list[Scenario], progress: bool = True,
            jobs: int | None = None) -> list[SimResult]:
    """Every scenario with every law, in that order; on ``jobs`` processes (default: every
    core). Each run is independent and deterministic, so the results do not depend on it."""
    work = [(sc, law) for sc in scenarios for law in LAW_NAMES]
    bar = Progress(len(work), "reproduce-paper", enabled=progress)
    jobs = min(jobs or os.cpu_count() or 1, len(work))
    if jobs <= 1:
        flown: Iterator[SimResult] = map(_fly, work)
        return [_counted(bar, job, r) for job, r in zip(work, flown, strict=True)]
    with ProcessPoolExecutor(max_workers=jobs) as pool:
        flown = pool.map(_fly, work)
        return [_counted(bar, job, r) for job, r in zip(work, flown, strict=True)]


def _counted(bar: Progress, job: tuple[Scenario, str], r: SimResult) -> SimResult:
    bar.update(1, f"{job[0].name} {job[1]}")
    return r


def result_record(r: SimResult) -> dict[str, Any]:
    sc = r.scenario
    return {
        **r.metrics,
        "scenario": sc.paper,
        "scenario_file": sc.name,
        "direction": direction(sc),
        "mirrored": sc.name.endswith("_mirrored"),
        "d_b_m": sc.lqr_d_b_m,
        "wind_m_s": sc.wind.speed_m_s,
        "bank_limit_deg": round(math.degrees(sc.bank.limit_rad), 6),
    }


def _fmt(v: Any) -> str:
    if v is None:
        return "never"
    if isinstance(v, float):
        return f"{v:.3f}" if abs(v) < 100 else f"{v:.1f}"
    return str(v)


def _fmt_col(key: str, v: Any) -> str:
    """One decimal count per column: metres to the centimetre, seconds and degrees to a
    tenth; ``never`` for a settle that did not happen."""
    if v is None:
        return "never"
    if isinstance(v, float):
        return f"{v:.2f}" if key.endswith("_m") else f"{v:.1f}"
    return str(v)


def _pick(results: list[SimResult], name: str, law: str) -> SimResult | None:
    for r in results:
        if r.scenario.name == name and r.law_name == law:
            return r
    return None


def write_figures(out: Path, results: list[SimResult]) -> list[tuple[str, str]]:
    from companion.app import plots
    figs: list[tuple[str, str]] = []
    s1 = [r for r in results if r.scenario.paper == "S1" and r.law_name == "lqr"]
    if s1:
        plots.ground_track(
            out / "fig2a_s1_tracks.png", s1[0].scenario.mission,
            [(f"d_b = {r.scenario.lqr_d_b_m:g} m", r.column("north_m")[:1500],
              r.column("east_m")[:1500]) for r in s1],
            "S1: straight line, lqr, every d_b (first 30 s)", zoom_to_tracks=True)
        figs.append(("fig2a_s1_tracks.png", "S1 ground tracks, lqr, d_b = 4-7 m (paper Fig. 2a)"))
    db4 = [r for r in results if r.scenario.paper == "S1" and r.scenario.lqr_d_b_m == 4.0]
    if db4:
        plots.time_series(
            out / "fig2b_s1_ys_db4.png",
            [(r.law_name, r.column("t_s"), r.column("ys_m")) for r in db4],
            "ys (m, + right)", "S1, d_b = 4 m: cross-track error, all laws", ylim=(-10, 55))
        figs.append(("fig2b_s1_ys_db4.png", "S1 ys for d_b = 4 m, all laws (paper Fig. 2b)"))
    s2 = [r for r in results if r.scenario.paper == "S2" and r.law_name == "lqr"]
    if s2:
        plots.ground_track(
            out / "fig3_s2_tracks.png", s2[0].scenario.mission,
            [(r.scenario.name, r.column("north_m"), r.column("east_m")) for r in s2],
            "S2: 600 m circle, no wind, lqr, several starts")
        figs.append(("fig3_s2_tracks.png", "S2 ground tracks from several starts (paper Fig. 3a)"))
    s3 = [r for r in results if r.scenario.paper == "S3" and r.law_name in ("lqr", "lqr-paper")]
    if s3:
        plots.time_series(
            out / "fig4_s3_ys.png",
            [(f"{r.law_name}, wind {r.scenario.wind.speed_m_s:g} m/s", r.column("t_s"),
              r.column("ys_m")) for r in s3],
            "ys (m, + outside)", "S3: 600 m circle from 50 m off, with and without wind",
            ylim=(-10, 55))
        figs.append(("fig4_s3_ys.png", "S3 ys with and without wind: lqr against the "
                     "paper-faithful lqr-paper (paper Fig. 4)"))
    s4 = [r for r in results if r.scenario.paper == "S3" and r.scenario.wind.speed_m_s > 0]
    if s4:
        plots.time_series(
            out / "fig5_s4_s3_laws.png",
            [(r.law_name, r.column("t_s"), r.column("ys_m")) for r in s4],
            "ys (m, + outside)", "S4: the windy circle with every law", ylim=(-20, 55))
        figs.append(("fig5_s4_s3_laws.png", "S4: the windy circle flown by all four laws"))
    return figs


def _discussion(results: list[SimResult]) -> str:
    def m(name: str, law: str, key: str) -> Any:
        r = _pick(results, name, law)
        return None if r is None else r.metrics[key]

    def worst(paper: str, law: str, key: str) -> float:
        vals = [r.metrics[key] for r in results
                if r.scenario.paper == paper and r.law_name == law and r.metrics[key] is not None
                and not r.scenario.name.endswith("_mirrored")]
        return max(vals) if vals else math.nan

    lines = [
        "## Where we agree with the paper, and where we do not",
        "",
        f"- **Straight line (S1).** Our `lqr` holds the line to "
        f"{worst('S1', 'lqr', 'steady_max_abs_ys_m'):.4f} m at most in the steady window for "
        f"every d_b (the paper: at most 0.2 m), settles within 1 m after at most "
        f"{worst('S1', 'lqr', 'settle_time_s'):.1f} s from 50 m off and overshoots by at most "
        f"{worst('S1', 'lqr', 'overshoot_m'):.2f} m. The paper's own formulas (`lqr-paper`) "
        f"also hold the line ({worst('S1', 'lqr-paper', 'steady_max_abs_ys_m'):.4f} m) but "
        f"overshoot by up to {worst('S1', 'lqr-paper', 'overshoot_m'):.1f} m: its eq. 17 is "
        "undefined beyond d_b, so from 50 m off it flies on its saturation guard, and its "
        "under-damped printed gains overshoot. The paper's \"without overshoot\" claim holds "
        "for our corrected law, not for the law as printed.",
        f"- **Circle, windy (S3).** The paper reports a steady error of about 4-5 m that never "
        f"goes to zero. The law as printed reproduces exactly that: steady mean "
        f"{m('s3_wind', 'lqr-paper', 'steady_mean_ys_m'):.2f} m, max "
        f"{m('s3_wind', 'lqr-paper', 'steady_max_abs_ys_m'):.2f} m in the 5 m/s wind, "
        f"{m('s3_nowind', 'lqr-paper', 'steady_mean_ys_m'):.2f} m without wind. The cause is "
        "the missing curvature feed-forward (notes, slip 5): the feedback alone must supply "
        "V^2/R, so it needs a standing error. It is not wind: the offset is the same with and "
        "without it, which is the paper's own observation (\"a fixed offset\"). With the "
        f"corrected gains and the feed-forward, `lqr` holds "
        f"{m('s3_wind', 'lqr', 'steady_max_abs_ys_m'):.3f} m at most (mean "
        f"{m('s3_wind', 'lqr', 'steady_mean_ys_m'):.3f} m) in the same wind.",
        f"- **Circle, several starts (S2).** Every start converges with `lqr` (steady max "
        f"{worst('S2', 'lqr', 'steady_max_abs_ys_m'):.3f} m), including the start 500 m "
        "outside flying the wrong way round: the bounded intercept keeps it from circling. "
        f"The paper's law settles {worst('S2', 'lqr-paper', 'steady_mean_ys_m'):.1f} m "
        "outside (the paper: at most 4 m). " + _s2_where_lqr_is_worse(results),
        f"- **Other laws (S4).** On the windy circle `l1` (ArduPilot's form) holds "
        f"{m('s3_wind', 'l1', 'steady_max_abs_ys_m'):.2f} m at most and `linear` "
        f"{m('s3_wind', 'linear', 'steady_max_abs_ys_m'):.2f} m (it has no feed-forward "
        "either). We do **not** reproduce the paper's -15..20 m swings of the nonlinear law, "
        "nor its 60 s settling: our L1 has ArduPilot's loiter law with its centripetal term "
        "and flies an ideal point mass with a 0.3 s roll lag. On the line, `l1` overshoots "
        f"by {m('s1_db4', 'l1', 'overshoot_m'):.2f} m and `linear` by "
        f"{m('s1_db4', 'linear', 'overshoot_m'):.2f} m; `lqr` settles fastest "
        f"({m('s1_db4', 'lqr', 'settle_time_s'):.1f} s against "
        f"{m('s1_db4', 'l1', 'settle_time_s'):.1f} s for l1 and "
        f"{_fmt(m('s1_db4', 'linear', 'settle_time_s'))} s for linear), as the paper says.",
        real_autopilot_section(),
    ]
    return "\n".join(lines) + "\n"


def real_autopilot_section() -> str:
    from companion.app.realref import real_autopilot_section as section

    return section()


def _s2_where_lqr_is_worse(results: list[SimResult]) -> str:
    """Every S2 start (both directions) and metric where another law that settles beats
    `lqr` by more than 0.01 (m or s), in one sentence; or that none does."""
    keys = (("settle_time_s", "settles", "s"), ("overshoot_m", "overshoots", "m"),
            ("max_abs_ys_m", "strays", "m"), ("steady_max_abs_ys_m", "holds", "m"))
    worse: list[str] = []
    for r in results:
        if r.scenario.paper != "S2" or r.law_name != "lqr":
            continue
        for key, verb, unit in keys:
            mine = r.metrics[key]
            for o in results:
                if o.scenario.name != r.scenario.name or o.law_name == "lqr":
                    continue
                v = o.metrics[key]
                if o.metrics["settle_time_s"] is None:
                    continue  # a law that never settles is better at nothing here
                if v is None or (mine is not None and v >= mine - 0.01):
                    continue
                worse.append(f"on `{r.scenario.name}` `{o.law_name}` {verb} "
                             f"{_fmt(v)} {unit} against {_fmt(mine)} {unit} for `lqr` "
                             f"({key})")
    if not worse:
        return ("`lqr` is no worse than any other law on any S2 start, in either direction, "
                "on settle time, overshoot, max |ys| and steady max.")
    return "Where `lqr` is worse on S2: " + "; ".join(worse) + "."


def _asymmetry(results: list[SimResult]) -> str:
    """The direction table (S2/S3, each law, ccw against its mirror) and what it shows."""
    lines = ["## Direction: the circles flown both ways", "",
             "The paper flies its circles counter-clockwise only. Each S2/S3 scenario is also "
             "flown mirrored (clockwise, start, heading and wind mirrored); a law without a "
             "preferred side gives the same |ys|.", "",
             "| scenario | law | steady mean ccw (m) | steady mean cw (m) | steady max ccw | "
             "steady max cw | settle ccw (s) | settle cw (s) |", "|" + "---|" * 8]
    spread: dict[str, float] = {}
    for r in results:
        if r.scenario.paper not in ("S2", "S3") or r.scenario.name.endswith("_mirrored"):
            continue
        m = _pick(results, r.scenario.name + "_mirrored", r.law_name)
        if m is None:
            continue
        a, b = r.metrics, m.metrics
        lines.append(f"| {r.scenario.name} | `{r.law_name}` | {_fmt(a['steady_mean_ys_m'])} | "
                     f"{_fmt(b['steady_mean_ys_m'])} | {_fmt(a['steady_max_abs_ys_m'])} | "
                     f"{_fmt(b['steady_max_abs_ys_m'])} | {_fmt(a['settle_time_s'])} | "
                     f"{_fmt(b['settle_time_s'])} |")
        d = abs(a["steady_max_abs_ys_m"] - b["steady_max_abs_ys_m"])
        spread[r.law_name] = max(spread.get(r.law_name, 0.0), d)
    paper = [(r, _pick(results, r.scenario.name + "_mirrored", "lqr-paper")) for r in results
             if r.law_name == "lqr-paper" and r.scenario.paper in ("S2", "S3")
             and not r.scenario.name.endswith("_mirrored")]
    pairs = [(a.metrics["steady_max_abs_ys_m"], b.metrics["steady_max_abs_ys_m"],
              a.scenario.name) for a, b in paper if b is not None]
    lines.append("")
    if pairs:
        worst = max(pairs, key=lambda p: p[1] / max(p[0], 1e-9))
        lines.append(
            f"The paper's law (`lqr-paper`) is not symmetric: its eq. 17 uses the signed ys, "
            f"so q1 is weaker on one side of the path, and on a clockwise circle ys = R - d "
            f"puts the centripetal standing error on that weak side. On `{worst[2]}` its "
            f"steady max is {_fmt(worst[0])} m counter-clockwise and {_fmt(worst[1])} m "
            f"clockwise ({worst[1] / max(worst[0], 1e-9):.1f} times). The direction changes "
            f"the steady max of the other laws by at most "
            + ", ".join(f"{_fmt(spread[k])} m (`{k}`)" for k in sorted(spread)
                        if k != "lqr-paper") + ".")
    return "\n".join(lines) + "\n"


def write_report(out: Path, results: list[SimResult], figs: list[tuple[str, str]]) -> None:
    head = ["scenario", "file", "law"] + list(TABLE_KEYS)
    rows = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in results:
        rows.append("| " + " | ".join(
            [r.scenario.paper, r.scenario.name, f"`{r.law_name}`"]
            + [_fmt_col(k, r.metrics[k]) for k in TABLE_KEYS]) + " |")
    text = [
        "# The seed paper reproduced",
        "",
        "Generated by `companion reproduce-paper`. Every scenario of `configs/scenarios/` "
        "flown in simulated time with each law: `lqr` (ours: correct gains, |ys| adaptation, "
        "feed-forward, bounded intercept, wind triangle, bank trim), `lqr-paper` (the paper's "
        "formulas as printed, **slips included on purpose**), `linear` (PD on ys and V_ys), "
        "`l1` (ArduPilot's form) and `npfg` (PX4's nonlinear path following). ys is positive "
        "right of the path; on the paper's counter-clockwise circles that is outside (the "
        "paper's y = d - R), on the mirrored clockwise ones (`*_mirrored`) inside.",
        "",
        "Metrics (companion/core/metrics.py): **max |ys|** over the run; **settle**: the time "
        "from the run's start after which |ys| stays within 1 m to the end (`never`: it does "
        "not); **steady max / mean / rms**: max |ys|, mean ys and rms ys over the steady "
        "window, the last half of the run; **overshoot**: the largest excursion past the path "
        "to the side opposite the initial error, after first crossing it; **max |bank|**: the "
        "largest bank flown. Metres to the centimetre and seconds to a tenth in the table.",
        "",
        *rows,
        "",
        _discussion(results),
        _asymmetry(results),
        "## Figures",
        "",
    ]
    for name, caption in figs:
        text += [f"### {caption}", "", f"![{caption}]({name})", ""]
    (out / "report.md").write_text("\n".join(text))


def reproduce_command(out_dir: str, scenario_dir: str | None = None,
                      progress: bool = True) -> list[dict[str, Any]]:
    scenarios = find_scenarios(Path(scenario_dir) if scenario_dir else default_scenario_dir())
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    results = run_all(scenarios, progress)
    records = [result_record(r) for r in results]
    (out / "results.json").write_text(json.dumps(records, indent=2) + "\n")
    figs = write_figures(out, results)
    write_report(out, results, figs)
    return records
