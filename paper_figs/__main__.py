"""``python -m paper_figs``: the paper's §V figures and tables from lscbench results directories (harness §6)."""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd

from lscbench.cli import OneLineParser, parse_overrides, report_error, scenario_with_overrides
from lscbench.files import write_text
from lscbench.harness.api import run
from lscbench.harness.results import UNITS, write_csv
from lscbench.harness.stats import HEADLINE, Bootstrap, finished_rows, scored_rows, to_markdown
from lscbench.model.scenario import ConfigError, Scenario
from lscbench.profiles import PROFILES, get_profile
from paper_figs import claims, data, figures, report, tables

FIELD_LABELS = {"n_uavs": "number of UAVs M", "n_slots": "time slots per flight T"}
FIGURE_NAMES = {"n_uavs": ("fig5_sum_rate_vs_n_uavs", "table3_constraints_vs_n_uavs", "Table III"),
                "n_slots": ("fig6_sum_rate_vs_n_slots", "table4_constraints_vs_n_slots", "Table IV")}
PAPER_TABLES = {"n_uavs": claims.PAPER_TABLE_III, "n_slots": claims.PAPER_TABLE_IV}
BEYOND_PAPER = ("sample_efficiency", "performance_profiles", "rate_vs_decision_time", "gap_decomposition",
                "experience_sweep")
"""The figures harness §6 adds to the paper's, each with its table."""
OUTPUTS = ("fig3_learning_curves", "fig4_trajectories", "convergence", "table2_sensing_snr", "summary_base_scenario",
           *(name for names in FIGURE_NAMES.values() for name in names[:2]), *BEYOND_PAPER, "experience_saturation",
           "questions", "compute", "claims")
SUFFIXES = (".png", ".pdf", ".csv", ".md")


def build_parser() -> OneLineParser:
    parser = OneLineParser(prog="python -m paper_figs",
                           description="Rebuild the paper's §V figures and tables from results directories.")
    parser.add_argument("--results", action="append", default=[], metavar="DIR",
                        help="a compare --out folder (repeatable; default: the --run folders under --root)")
    parser.add_argument("--profile", default="quick", help=f"training budget: {', '.join(PROFILES)}")
    parser.add_argument("--run", action="store_true", help="first run or resume the comparisons the figures need")
    parser.add_argument("--root", default=None, help="where the comparisons are kept and --run resumes them "
                                                     "(default: benchmarks/results/<profile>)")
    parser.add_argument("--out", default=None, help="output folder (default: paper_figs/out/<profile>)")
    parser.add_argument("--scenario", default="default", help="the base scenario: a preset or a .toml file")
    parser.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                        help="override a field of the base scenario")
    parser.add_argument("--episodes", type=int, default=16, help="eval episodes of each --run comparison (>= 1)")
    parser.add_argument("--jobs", type=int, default=2, help="worker processes of each --run comparison (>= 1)")
    parser.add_argument("--executor", default="local", choices=["local", "ray"], help="where --run's units run")
    parser.add_argument("--ray-address", default=None, help="the Ray cluster of --executor ray (e.g. auto)")
    parser.add_argument("--episode", type=int, default=0, help="eval episode of the trajectory figure (>= 0)")
    parser.add_argument("--uav", type=int, default=0, help="UAV of the trajectory figure (0 … M−1)")
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    started = time.perf_counter()
    try:
        base = scenario_with_overrides(args.scenario, args.set)
        get_profile(args.profile)
        if args.uav < 0 or args.uav >= base.n_uavs:
            raise ConfigError(f"--uav: must be in 0 … {base.n_uavs - 1} (the base scenario's UAVs), got {args.uav}")
        if args.episode < 0:
            raise ConfigError(f"--episode: must be >= 0, got {args.episode}")
        root = Path(args.root or Path("benchmarks") / "results" / args.profile)  # harness §6: the published units
        command = ["python", "-m", "paper_figs", *(argv if argv is not None else sys.argv[1:])]
        status = run_comparisons(args, root, command) if args.run else 0
        directories = [Path(d) for d in args.results] or [
            root / c.name for c in data.PLAN if (root / c.name / UNITS).is_dir()]
        if not directories:
            raise ConfigError(f"--root: no results under {root}; run with --run, or name folders with --results")
        results = data.load_results(directories, data.plan_scenarios(base), "--results" if args.results else "--root")
        runs = runs_text(results, args.profile)
        recorded = data.select(results.slots, base)["episode"]
        if len(recorded) and args.episode not in set(recorded):
            raise ConfigError(f"--episode: the results hold eval episodes {recorded.min()} … {recorded.max()} "
                              f"of the base scenario, got {args.episode}")
        out = Path(args.out or Path("paper_figs") / "out" / args.profile)  # beside results/, from the repo root
        out.mkdir(parents=True, exist_ok=True)
        for stem in OUTPUTS:  # a figure these results cannot make must not survive from an earlier build
            for suffix in SUFFIXES:
                (out / stem).with_suffix(suffix).unlink(missing_ok=True)
        written, skipped = build_outputs(results, base, args, out, runs)
        written += experience_outputs(root, base, data.select(results.episodes, base), out, skipped)
        if args.out is None:  # the published outputs: the report quotes them (a custom --out is not published)
            written += write_report(out.parent, skipped)
    except ConfigError as exc:
        return report_error(exc)
    for path in written:
        print(f"wrote {path}")
    for line in skipped:
        print(f"skipped {line}", file=sys.stderr)
    print(f"paper_figs: {len(written)} files in {out} from {', '.join(map(str, directories))} "
          f"({time.perf_counter() - started:.1f} s)")
    return status


def write_report(root: Path, skipped: list[str]) -> list[Path]:
    """REPORT.md beside ``root`` (``paper_figs/out``), rendered from its template and the tables of both
    profiles under ``root``; skipped, with the reason, when a table it quotes is missing."""
    try:
        text = report.render_report(root)
    except report.ReportError as exc:
        skipped.append(f"REPORT.md: {exc}")
        return []
    path = root.parent / "REPORT.md"
    write_text(path, text)
    return [path]


def run_comparisons(args, root: Path, command: list[str]) -> int:
    """Run or resume each comparison of ``data.PLAN`` in ``root``; 1 if any unit failed, else 0."""
    status = 0
    for planned in data.PLAN:
        out = root / planned.name
        print(f"paper_figs: {planned.name}: {', '.join(planned.methods)} in {out}", file=sys.stderr)
        results = run(methods=planned.methods, scenario=args.scenario,
                      overrides=planned.overrides(parse_overrides(args.set)), sweeps=planned.sweeps(),
                      profile=args.profile, episodes=args.episodes, jobs=args.jobs, executor=args.executor,
                      ray_address=args.ray_address, out=out, resume=True, command=command)
        print(results.table(), end="")
        status = max(status, int(bool(results.errors)))
    return status


def runs_text(results: data.StoredResults, profile_name: str) -> str:
    """'profile P, R runs' (R: the most runs of any learner), for the claims table.

    Rows are told apart by scenario, method, run and episode, not by training budget, so units made with
    another profile than ``profile_name`` would mix silently; they are refused.
    """
    other = sorted(results.profiles - {profile_name})
    if other:
        raise ConfigError(f"--profile: the results hold units made with profile {', '.join(other)}, "
                          f"not {profile_name}")
    learned = results.episodes[results.episodes["method"].isin(set(results.curves["method"]))] \
        if len(results.curves) else results.episodes.iloc[:0]
    runs = int(learned.groupby("method")["run"].nunique().max()) if len(learned) else 0
    return f"profile {profile_name}, {runs} runs" if runs else f"profile {profile_name}"


def write_table(frame: pd.DataFrame, stem: Path, markdown: str | None = None) -> list[Path]:
    """``stem``.csv and ``stem``.md (``markdown``, or the frame as a Markdown table)."""
    write_csv(stem.with_suffix(".csv"), frame)
    write_text(stem.with_suffix(".md"), markdown if markdown is not None else to_markdown(frame))
    return [stem.with_suffix(".csv"), stem.with_suffix(".md")]


def build_outputs(results: data.StoredResults, base: Scenario, args, out: Path, runs: str
                  ) -> tuple[list[Path], list[str]]:
    """Every figure and table whose rows the results hold; returns the files written and what was skipped."""
    boot = Bootstrap()
    written, skipped, found = [], [], []
    episodes = data.select(results.episodes, base)
    slots = data.select(results.slots, base)
    curves = data.select(results.curves, base) if len(results.curves) else results.curves
    bound = float(tables.oracle_bound(slots).get(base.content_hash(), float("nan")))
    if len(episodes) == 0:
        skipped.append(f"Fig. 3, Table II, Fig. 4: no results for the base scenario {base.content_hash()}")
        found += [claims.convergence_claim(pd.DataFrame(), runs), *claims.sensing_claims(
            tables.sensing_table(episodes, curves, base.snr_min), base.snr_min, runs),
            *claims.relative_claims(episodes, runs, boot)]
    else:
        if len(curves):
            figure = figures.learning_curves(curves, figures.reference_levels(episodes, bound))
            written += figures.save(figure, out / "fig3_learning_curves")
            convergence = tables.convergence_table(curves)
            written += write_table(convergence, out / "convergence")
            found.append(claims.convergence_claim(convergence, runs))
        else:
            skipped.append("Fig. 3: no training curves for the base scenario")
            found.append(claims.convergence_claim(pd.DataFrame(), runs))
        sensing = tables.sensing_table(episodes, curves, base.snr_min)
        written += write_table(sensing, out / "table2_sensing_snr")
        found += claims.sensing_claims(sensing, base.snr_min, runs)
        if len(slots[(slots["episode"] == args.episode) & (slots["run"] == 0)]):
            written += trajectory_figure(slots, base, args, out)
        else:
            skipped.append(f"Fig. 4: no recorded positions of run 0 on eval episode {args.episode}")
        written += write_table(tables.versus_table(episodes, slots, None, boot, results.train_s),
                               out / "summary_base_scenario")
        found += claims.relative_claims(episodes, runs, boot)
    for field in ("n_uavs", "n_slots"):
        figure_name, table_name, paper_name = FIGURE_NAMES[field]
        rows = data.select(results.episodes, base, vary=field)
        constraints = tables.constraint_table(rows, field)
        if rows[field].nunique() >= 2:
            versus = tables.versus_table(rows, data.select(results.slots, base, vary=field), field, boot)
            written += figures.save(figures.versus(versus, field, FIELD_LABELS[field]), out / figure_name)
            written += write_table(versus, out / f"{figure_name}")
            written += write_table(constraints, out / table_name, tables.constraint_markdown(constraints, field))
        else:  # the claims below still say which of them these results cannot judge
            skipped.append(f"{figure_name}, {table_name}: results hold {rows[field].nunique()} value(s) of {field}")
        found += claims.grid_claims(constraints, field, PAPER_TABLES[field], paper_name, runs)
        found += claims.gap_claims(rows, field, runs, boot)
        found += claims.monotone_claims(rows, field, runs, boot)
        if field == "n_slots":
            found += claims.every_point_claim(rows, runs, boot)
    written += beyond_paper(results, base, episodes, curves, bound, out, skipped)
    table = claims.claims_table(found)
    written += write_table(table, out / "claims")
    return written, skipped


def beyond_paper(results: data.StoredResults, base: Scenario, episodes: pd.DataFrame, curves: pd.DataFrame,
                 bound: float, out: Path, skipped: list[str]) -> list[Path]:
    """harness §6's four figures beyond the paper, each with its table: sample efficiency and rate against
    decision time on the base scenario (its ``episodes``, ``curves`` and oracle ``bound``), performance profiles
    and the gap decomposition over the grid; and the grid's compute table and the base scenario's pairwise
    questions."""
    written = []
    efficiency = tables.sample_efficiency_table(curves)
    if len(efficiency):
        figure = figures.sample_efficiency(efficiency, figures.reference_levels(episodes, bound))
        written += figures.save(figure, out / "sample_efficiency") + write_table(efficiency, out / "sample_efficiency")
    else:
        skipped.append("sample_efficiency: no val checkpoints in the base scenario's training curves")
    if len(episodes):
        written += write_table(tables.question_table(episodes, Bootstrap()), out / "questions")
        decision = tables.decision_table(episodes, results.train_s)
        written += figures.save(figures.rate_against_decision_time(decision), out / "rate_vs_decision_time")
        written += write_table(decision, out / "rate_vs_decision_time")
    else:
        skipped.append("rate_vs_decision_time: no results for the base scenario")
    grid = pd.concat([data.select(results.episodes, base, vary=field) for field in FIELD_LABELS]).drop_duplicates(
        data.KEYS["episodes"])
    scores = tables.normalised_scores(grid)
    if len(scores):
        profile = tables.performance_profile(scores, np.linspace(0.0, 1.0, 201))
        counts = scores.groupby("method")["scenario_hash"].nunique().to_dict()
        written += figures.save(figures.performance_profiles(profile, counts), out / "performance_profiles")
        written += write_table(tables.performance_profile_table(scores), out / "performance_profiles")
    else:
        skipped.append("performance_profiles: no scenario of the grid holds both random and sca")
    grid_slots = pd.concat([data.select(results.slots, base, vary=field) for field in FIELD_LABELS]
                           ).drop_duplicates(data.KEYS["slots"])
    gaps = tables.gap_table(grid, grid_slots)
    base_gaps = gaps[(gaps["n_uavs"] == base.n_uavs) & (gaps["n_slots"] == base.n_slots)]
    if (base_gaps["paired"] > 0).any():
        written += figures.save(figures.gap_decomposition(base_gaps), out / "gap_decomposition")
    else:
        skipped.append("gap_decomposition figure: no method and oracle both feasible on an episode of the base "
                       "scenario")
    if len(gaps):
        written += write_table(gaps, out / "gap_decomposition")
    else:
        skipped.append("gap_decomposition: no scenario of the grid holds sca and another method")
    written += write_table(tables.compute_table(grid, results.train_s, data.planned_methods(base)), out / "compute")
    return written


def experience_outputs(root: Path, base: Scenario, episodes: pd.DataFrame, out: Path, skipped: list[str]
                       ) -> list[Path]:
    """The experience sweep's figure and tables (methods.md §9) from the folders under ``root`` / experience,
    with the base scenario's ``sca-direct`` and ``sca`` (its ``episodes``) as levels."""
    sweep = data.load_sweep(root, base)
    if not len(sweep):
        skipped.append(f"experience_sweep: no sweep units of the base scenario under {root / data.EXPERIENCE}")
        return []
    levels = {m: {"feasible": scored_rows(rows)[HEADLINE].mean(),
                  "raw": finished_rows(rows)["sum_rate"].mean()}
              for m in (data.DIRECT, data.ORACLE) if len(rows := episodes[episodes["method"] == m])}
    experience = tables.experience_table(sweep, levels)
    written = figures.save(figures.experience_sweep(experience, levels), out / "experience_sweep")
    written += write_table(experience, out / "experience_sweep")
    return written + write_table(tables.saturation_table(experience), out / "experience_saturation")


def trajectory_figure(slots: pd.DataFrame, base: Scenario, args, out: Path) -> list[Path]:
    """Fig. 4 from the recorded positions of run 0 of every method on eval episode ``--episode``; the start and
    destination come from the seeded episode (``data.recorded_episode``)."""
    chosen = slots[(slots["episode"] == args.episode) & (slots["run"] == 0)]
    episode = data.recorded_episode(base, chosen)
    figure = figures.trajectories(chosen, args.uav, base.gbs_xy, episode.uav_start[0, args.uav],
                                  episode.uav_end[0, args.uav])
    return figures.save(figure, out / "fig4_trajectories")


if __name__ == "__main__":
    import matplotlib

    # The command only writes files. Set here, not in figures.py: there it switched a notebook that imported
    # paper_figs to Agg, and its figures stopped showing.
    matplotlib.use("Agg")
    sys.exit(main())
