"""paper_figs and the notebooks, on smoke results made here (harness §6)."""

from __future__ import annotations

import shutil
from pathlib import Path

import matplotlib.image
import nbformat
import numpy as np
import pandas as pd
import pytest
from nbclient import NotebookClient

from lscbench.cli import parse_overrides, scenario_with_overrides
from lscbench.harness.api import run
from lscbench.model.scenario import ConfigError, Scenario
from paper_figs import __main__ as paper_figs_main
from paper_figs import claims, data, figures, tables

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.xdist_group("paper-figs")  # one worker builds ``built`` once for the module's tests
NOTEBOOKS = sorted((ROOT / "notebooks").glob("*.ipynb"))
# Short flights with faster UAVs (the boxes stay reachable), so the oracle's smoke runs take seconds.
SMALL = ["n_antennas=4", "n_uavs=2", "n_slots=8", "uav_speed=50"]
# The paper's grids shrunk to what a test affords; as in data.PLAN, the base scenario has its own folder and the
# sweeps leave it out. apg stands for the learners beyond the paper (apg-hybrid and deeplsc-tuned cost more, and
# deeplsc-tuned has no tuned file for this scenario).
SMOKE_METHODS = ("sca", "sca-direct", "random", *data.LEARNERS, "apg")
SMOKE_PLAN = (data.PlannedRun("default", None, (), SMOKE_METHODS),
              data.PlannedRun("vs-n_uavs", "n_uavs", (3,), SMOKE_METHODS),
              data.PlannedRun("vs-n_slots", "n_slots", (12,), SMOKE_METHODS))
SWEEP_BUDGETS = (4, 40)
FIGURES = ["fig3_learning_curves", "fig4_trajectories", "fig5_sum_rate_vs_n_uavs", "fig6_sum_rate_vs_n_slots",
           *paper_figs_main.BEYOND_PAPER]
TABLES = ["table2_sensing_snr", "table3_constraints_vs_n_uavs", "table4_constraints_vs_n_slots", "convergence",
          "summary_base_scenario", "fig5_sum_rate_vs_n_uavs", "fig6_sum_rate_vs_n_slots", "claims",
          *paper_figs_main.BEYOND_PAPER, "experience_saturation"]


def small_scenario() -> Scenario:
    return scenario_with_overrides("default", SMALL)


def figure_args(root: Path, out: Path, *extra: str) -> list[str]:
    sets = [item for text in SMALL for item in ("--set", text)]
    return ["--profile", "smoke", "--root", str(root), "--out", str(out), *sets, *extra]


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    """``paper_figs --run`` at smoke on the small scenario: results in ``root``, outputs in ``out``."""
    base = tmp_path_factory.mktemp("paper_figs")
    root, out = base / "results", base / "out"
    for budget in SWEEP_BUDGETS:  # the experience sweep, shrunk to one learner at two budgets
        run(methods=["apg"], scenario="default", overrides=parse_overrides(SMALL), profile="smoke",
            episodes=2, simulated_episodes=budget, out=root / data.EXPERIENCE / f"sim-{budget}", progress=False)
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(data, "PLAN", SMOKE_PLAN)
        code = paper_figs_main.main(figure_args(root, out, "--run", "--episodes", "2", "--jobs", "1"))
    assert code == 0
    return root, out


def load(root: Path, *names: str) -> data.StoredResults:
    """The smoke results of the named folders (default: all of SMOKE_PLAN's)."""
    return data.load_results([root / name for name in names or [c.name for c in SMOKE_PLAN]],
                             data.plan_scenarios(small_scenario(), SMOKE_PLAN))


def test_every_figure_and_table_is_written_and_valid(built):
    _, out = built
    for name in FIGURES:
        image = matplotlib.image.imread(out / f"{name}.png")
        assert image.ndim == 3 and min(image.shape[:2]) > 100, name
        assert np.ptp(image[..., :3]) > 0, f"{name}.png is blank"
        pdf = (out / f"{name}.pdf").read_bytes()
        assert pdf.startswith(b"%PDF") and pdf.rstrip().endswith(b"%%EOF"), name
    for name in TABLES:
        frame = pd.read_csv(out / f"{name}.csv")
        assert len(frame) > 0, name
        assert (out / f"{name}.md").read_text().count("|") > 4, name


def test_versus_tables_agree_with_the_episode_rows_and_respect_the_bound(built):
    root, out = built
    results = load(root)
    figure5 = pd.read_csv(out / "fig5_sum_rate_vs_n_uavs.csv")
    figure6 = pd.read_csv(out / "fig6_sum_rate_vs_n_slots.csv")
    # Fig. 5's M = 2 and Fig. 6's T = 8 point are the base scenario, found in its own folder.
    assert set(figure6["n_slots"]) == {8, 12}
    assert set(figure5["n_uavs"]) == {2, 3}
    for field, table in (("n_uavs", figure5), ("n_slots", figure6)):
        rows = data.select(results.episodes, small_scenario(), vary=field)
        raw = rows.groupby([field, "method"])["sum_rate"].mean()
        kept = rows.groupby([field, "method"]).apply(
            lambda g: np.where(g["feasible"], g["sum_rate"], 0.0).mean(), include_groups=False)
        for _, row in table.iterrows():
            method = row["method"].removesuffix(" (oracle)")
            assert row["sum_rate_mean"] == pytest.approx(raw[(row[field], method)], rel=1e-9)
            assert row["feasible_sum_rate_mean"] == pytest.approx(kept[(row[field], method)], rel=1e-9, abs=1e-12)
        for _, scenario in table.groupby(field):  # ranked by the feasible sum-rate (harness §1)
            assert np.all(np.diff(scenario["feasible_sum_rate_mean"].to_numpy()) <= 0)
        oracle = table[table["method"] == "sca (oracle)"]
        assert np.allclose(oracle["of_oracle"], 1.0)
        # The DPC sum capacity bounds every beamformer on the oracle's trajectory, the oracle's own included.
        assert np.all(oracle["dpc_bound_oracle"] >= oracle["sum_rate_mean"])
        assert np.all(table["bf_efficiency"] <= 1.0 + 1e-9)


def test_table_ii_and_the_constraint_tables_count_the_episodes(built):
    root, out = built
    results = load(root)
    episodes = data.select(results.episodes, small_scenario())
    episodes = episodes[episodes["status"] == "ok"]
    sensing = pd.read_csv(out / "table2_sensing_snr.csv").set_index("method")
    for method, rows in episodes.groupby("method"):
        assert sensing.loc[method, "eval_sensing_snr_db"] == pytest.approx(rows["sensing_snr_db"].mean())
        assert sensing.loc[method, "sensing_ok_%"] == pytest.approx(100 * rows["sensing_ok"].mean())
    table3 = pd.read_csv(out / "table3_constraints_vs_n_uavs.csv")
    mission = table3[(table3["constraint"] == "mission") & (table3["n_uavs"] == 2)].set_index("method")
    for method, rows in episodes.groupby("method"):
        assert mission.loc[method, "met_%"] == pytest.approx(100 * rows["mission_ok"].mean())
        assert bool(mission.loc[method, "met"]) == bool(rows["mission_ok"].all())


def test_the_trajectory_figure_draws_the_recorded_positions(built, tmp_path, monkeypatch):
    root, _ = built
    results = load(root, "default")
    base = small_scenario()
    slots = data.select(results.slots, base)
    # Move one method's recorded path: the figure must follow the record, not recompute a trajectory.
    moved = slots.copy()
    shift = moved["method"] == "deeplsc"
    moved.loc[shift, "u1_x"] += 17.0
    drawn = []
    monkeypatch.setattr(figures, "save", lambda figure, stem: drawn.append(figure) or [])
    args = paper_figs_main.build_parser().parse_args(["--episode", "1", "--uav", "1"])
    paper_figs_main.trajectory_figure(moved, base, args, tmp_path)
    lines = {line.get_label(): line for line in drawn[0].axes[0].get_lines()}
    for method in data.methods_present(moved):
        recorded = moved[(moved["method"] == method) & (moved["episode"] == 1) & (moved["run"] == 0)]
        recorded = recorded.sort_values("slot")
        line = lines[figures.style(method)["label"]]
        np.testing.assert_array_equal(line.get_xdata(), recorded["u1_x"].to_numpy())
        np.testing.assert_array_equal(line.get_ydata(), recorded["u1_y"].to_numpy())
    target = lines["target path"]
    np.testing.assert_array_equal(target.get_ydata(), recorded["target_y"].to_numpy())
    # Endpoints come from the seeded episode only when it is the recorded one.
    wrong = moved.assign(episode_hash="0" * 16)
    with pytest.raises(ConfigError, match="--scenario"):
        paper_figs_main.trajectory_figure(wrong, base, args, tmp_path)


@pytest.mark.parametrize("argv, field", [
    (["--profile", "huge"], "profile"),
    (["--uav", "2"], "--uav"),
    (["--episode", "99"], "--episode"),
    (["--results", "/nonexistent/folder"], "--results"),
    (["--root", "/nonexistent/root"], "--root: no results under /nonexistent/root"),  # it said --results
    (["--set", "n_uavs=0"], "n_uavs"),
    (["--profile", "quick"], "--profile"),  # the fixture's results are smoke results
])
def test_bad_input_is_one_line_naming_the_field(built, tmp_path, capsys, argv, field):
    root, _ = built
    out = tmp_path / "out"
    code = paper_figs_main.main(figure_args(root, out, *argv))
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert len(err) == 1 and err[0].startswith("error: ") and field in err[0]
    assert not out.exists() or not any(out.iterdir())


def test_claim_verdicts_follow_the_measured_differences():
    rng = np.random.default_rng(0)
    rows = []
    for method, level in (("deeplsc", 100.0), ("deeplsc-cne", 111.0), ("deeplsc-cer", 89.5), ("ac2", 20.0)):
        for run in range(3):
            for episode in range(12):
                rate = level + 10 * episode + rng.normal(0, 0.5)
                rows.append({"method": method, "run": run, "episode": episode, "scenario_hash": "s",
                             "episode_hash": f"e{episode}", "status": "ok", "sum_rate": rate, "feasible": True,
                             "feasible_sum_rate": rate})
    found = {c.claim: c.verdict for c in claims.relative_claims(pd.DataFrame(rows), "3 runs", claims.Bootstrap())}
    assert found["CNE +11.14 % over DeepLSC"] == claims.REPRODUCED
    # The same raw rates, but CNE misses its mission in every episode: its feasible sum-rate is 0 (harness §1).
    strayed = pd.DataFrame(rows)
    cne = strayed["method"] == "deeplsc-cne"
    strayed.loc[cne, "feasible"], strayed.loc[cne, "feasible_sum_rate"] = False, 0.0
    [judged] = [c for c in claims.relative_claims(strayed, "3 runs", claims.Bootstrap())
                if c.claim == "CNE +11.14 % over DeepLSC"]
    assert judged.verdict == claims.NOT_REPRODUCED and "-100.00%" in judged.ours and "raw " in judged.ours
    assert found["DeepLSC +11.68 % over CER"] == claims.REPRODUCED
    assert found["CER +15.88 % over AC2"] == claims.DIRECTION  # +93 %: the direction, not the size
    swapped = pd.DataFrame(rows).replace({"method": {"deeplsc": "deeplsc-cne", "deeplsc-cne": "deeplsc"}})
    again = {c.claim: c.verdict for c in claims.relative_claims(swapped, "3 runs", claims.Bootstrap())}
    assert again["CNE +11.14 % over DeepLSC"] == claims.NOT_REPRODUCED
    missing = pd.DataFrame(rows)[lambda f: f["method"] != "ac2"]
    assert {c.claim: c.verdict for c in claims.relative_claims(missing, "", claims.Bootstrap())}[
        "CER +15.88 % over AC2"] == claims.UNMEASURED


def test_convergence_is_the_episode_after_which_the_average_stays_near_its_end():
    episodes = np.arange(400)
    rate = np.where(episodes < 150, 10.0, 20.0)  # a step: the 200-episode average is within 5 % from 150 + 180 − 1
    curves = pd.DataFrame({"method": "deeplsc", "run": 0, "episode": episodes, "sum_rate": rate})
    average = tables.moving_average(curves)["value"].to_numpy()
    np.testing.assert_allclose(average[199], rate[:200].mean())
    np.testing.assert_allclose(average[10], rate[:11].mean())
    first_within = int(np.argmax(np.abs(average - 20.0) <= 0.05 * 20.0))
    assert tables.convergence_table(curves)["converged_episode_mean"].iloc[0] == first_within == 329


def test_committed_notebooks_carry_no_outputs():
    assert [p.name for p in NOTEBOOKS] == ["01_quickstart.ipynb", "02_drl_vs_optimisers.ipynb",
                                           "03_trajectories.ipynb", "04_sensing_calibration.ipynb",
                                           "05_learning_curves.ipynb", "06_why_learning_falls_short.ipynb"]
    for path in NOTEBOOKS:
        for cell in nbformat.read(path, as_version=4).cells:
            if cell.cell_type == "code":
                assert cell.outputs == [] and cell.execution_count is None, path.name


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_notebook_runs_top_to_bottom(built, tmp_path, path, monkeypatch):
    root, _ = built
    if path.stem == "03_trajectories":
        # Its figure draws inside a widget, which a kernel without a front end cannot render; drawn inline there,
        # the notebook hung past the timeout in 2 of 4 runs here (never with Agg), so the kernel draws off-screen.
        monkeypatch.setenv("MPLBACKEND", "Agg")
    else:  # the kernel inherits the environment: an exported Agg would hide the figures this test looks for
        monkeypatch.delenv("MPLBACKEND", raising=False)
    notebook = nbformat.read(path, as_version=4)
    first = notebook.cells[0]
    assert first.cell_type == "code" and first.source.lstrip("# ").count("RESULTS =") >= 1
    results = tmp_path / "quickstart" if path.stem == "01_quickstart" else root if path.stem.startswith("06") \
        else root / "default"
    first.source = f"RESULTS = {str(results)!r}\nN_EPISODES = 2\nWINDOW = 5"
    NotebookClient(notebook, timeout=300, kernel_name="python3",
                   resources={"metadata": {"path": str(tmp_path)}}).execute()
    if path.stem == "01_quickstart":
        assert (results / "summary.md").is_file()
    outputs = [output for cell in notebook.cells if cell.cell_type == "code" for output in cell.outputs]
    shown = [o for o in outputs if "image/png" in o.get("data", {})]
    if path.stem not in ("01_quickstart", "03_trajectories"):  # importing paper_figs once switched them to Agg
        assert shown, "its figures must show inline"
    texts = [o.get("text", "") + o.get("data", {}).get("text/plain", "") for o in outputs]
    assert not [t for t in texts if "Empty DataFrame" in t], "a table came out empty"


def test_usage_errors_are_one_line(capsys):
    with pytest.raises(SystemExit) as exit_:
        paper_figs_main.main(["--jobs", "two"])
    err = capsys.readouterr().err.strip().splitlines()
    assert exit_.value.code == 2 and len(err) == 1 and err[0].startswith("error: argument --jobs")


def test_a_rebuild_from_fewer_results_drops_what_they_cannot_support(built, tmp_path):
    root, built_out = built
    out = tmp_path / "out"
    shutil.copytree(built_out, out)  # the outputs of a build from every folder
    assert (out / "fig6_sum_rate_vs_n_slots.png").is_file()
    assert paper_figs_main.main(figure_args(root, out, "--results", str(root / "default"),
                                            "--results", str(root / "vs-n_uavs"))) == 0
    assert not (out / "fig6_sum_rate_vs_n_slots.png").exists()
    assert not (out / "table4_constraints_vs_n_slots.csv").exists()
    found = pd.read_csv(out / "claims.csv")
    table4 = found[found["claim"].str.startswith("Table IV")]
    assert len(table4) == 5 and set(table4["verdict"]) == {claims.UNMEASURED}


def test_two_units_of_one_run_are_an_error_naming_both(built, tmp_path):
    """A stale unit beside the one that replaced it under another key (``--resume`` after a retune): the reader
    refuses to pick one. The oracle's per-episode units of one run are not such a pair."""
    root, _ = built
    folder = tmp_path / "default"
    shutil.copytree(root / "default", folder)
    assert len(list((folder / "units").glob("sca-run0-*"))) == 2  # two episode blocks of one run: read as before
    assert len(load(root, "default").episodes) == len(data.load_results(
        [folder], data.plan_scenarios(small_scenario(), SMOKE_PLAN)).episodes)
    unit = next((folder / "units").glob("random-run0-*"))
    stale = unit.with_name(unit.name[:-8] + "00000000")
    shutil.copytree(unit, stale)
    with pytest.raises(ConfigError, match=r"both hold random run 0 on scenario [0-9a-f]+; remove the stale one$"
                       ) as error:
        data.load_results([folder], data.plan_scenarios(small_scenario(), SMOKE_PLAN))
    message = str(error.value)
    assert message.startswith("--results: ") and str(unit) in message and str(stale) in message


def sweep_rows(field: str, levels: dict) -> pd.DataFrame:
    """Ok eval rows of a synthetic sweep over ``field``: ``levels`` maps each value to {method: (run 0's level,
    run 1's, …)}; eval episode e (of 8) adds e to every run's level."""
    rows = [{"method": method, "run": run, "episode": episode, field: value, "scenario_hash": f"{field}{value}",
             "episode_hash": f"{field}{value}e{episode}", "status": "ok", "sum_rate": level + episode,
             "feasible": True, "feasible_sum_rate": level + episode}
            for value, by_method in levels.items() for method, runs in by_method.items()
            for run, level in enumerate(runs) for episode in range(8)]
    return pd.DataFrame(rows)


def test_pattern_claims_fail_on_a_measured_counterexample_before_the_grid_is_complete():
    frame = sweep_rows("n_uavs", {n_uavs: {"deeplsc": (a, a + 0.1), "deeplsc-cer": (b, b + 0.1)}
                                  for n_uavs, (a, b) in {2: (10.0, 30.0), 3: (12.0, 20.0), 4: (14.0, 10.0)}.items()})
    rising = {c.claim: c.verdict for c in claims.monotone_claims(frame, "n_uavs", "2 runs", claims.Bootstrap())}
    assert rising["deeplsc: sum-rate rises with n_uavs"] == claims.UNMEASURED  # rises so far; M = 5 missing
    assert rising["deeplsc-cer: sum-rate rises with n_uavs"] == claims.NOT_REPRODUCED  # already falls
    gap = claims.gap_claims(frame, "n_uavs", "2 runs", claims.Bootstrap())
    assert [c.verdict for c in gap] == [claims.NOT_REPRODUCED]  # CER clearly ahead at M = 2
    ahead = frame.replace({"method": {"deeplsc": "deeplsc-cer", "deeplsc-cer": "deeplsc"}})
    ahead = ahead[ahead["n_uavs"] == 2]
    assert [c.verdict for c in claims.gap_claims(ahead, "n_uavs", "", claims.Bootstrap())] == [claims.UNMEASURED]


def test_a_rise_of_the_means_that_the_runs_do_not_order_is_not_reproduced():
    """At each M one run sits far below the other, so the mean rises by 1 bps/Hz per step while the runs at
    consecutive values interleave: P(rise) is ½ on every episode, which the module's rule calls no clear
    difference. A rise the runs do order is reproduced."""
    frame = sweep_rows("n_uavs", {n_uavs: {"deeplsc": (50.0 + n_uavs - spread, 50.0 + n_uavs + spread),
                                           "ac2": (50.0 + n_uavs - 0.1, 50.0 + n_uavs + 0.1)}
                                  for n_uavs, spread in zip(claims.GRIDS["n_uavs"], (20.0, 25.0, 30.0, 35.0))})
    found = {c.claim: c for c in claims.monotone_claims(frame, "n_uavs", "2 runs", claims.Bootstrap())}
    interleaved = found["deeplsc: sum-rate rises with n_uavs"]
    assert interleaved.ours.startswith("55.5, 56.5, 57.5, 58.5") and "0.50 [0.50, 0.50]" in interleaved.ours
    assert interleaved.verdict == claims.NOT_REPRODUCED
    assert found["ac2: sum-rate rises with n_uavs"].verdict == claims.REPRODUCED


def test_deeplsc_ahead_of_cer_by_its_mean_alone_at_one_t_breaks_the_every_point_claim():
    # DeepLSC 30 % ahead by its mean everywhere; at T = 60 its runs straddle CER's, so the lead is unclear there.
    frame = sweep_rows("n_slots", {n_slots: {"deeplsc": (60.0, 200.0) if n_slots == 60 else (129.0, 131.0),
                                             "deeplsc-cer": (99.0, 101.0)} for n_slots in claims.GRIDS["n_slots"]})
    [claim] = claims.every_point_claim(frame, "2 runs", claims.Bootstrap())
    assert "(unclear) at T=60" in claim.ours and claim.verdict == claims.NOT_REPRODUCED
    [claim] = claims.every_point_claim(frame[frame["n_slots"] != 60], "2 runs", claims.Bootstrap())
    assert claim.verdict == claims.UNMEASURED  # clearly ahead at T = 40, 50, 70; T = 60 missing


def synthetic_grid() -> tuple[pd.DataFrame, pd.DataFrame]:
    """Episode rows on two scenarios (M = 2, 3) whose levels are known, every one feasible but apg's episode 3, and
    their slots: two per episode, whose DPC bounds sum to the method's level + 20 + the episode number (the
    oracle's to 130)."""
    levels = {"random": 10.0, "sca": 110.0, "sca-direct": 80.0, "apg": 95.0, "apg-hybrid": 100.0,
              "deeplsc": 30.0, "ac2": 60.0}
    rows, slots = [], []
    for n_uavs in (2, 3):
        for method, level in levels.items():
            for run in range(1 if method in ("random", "sca", "sca-direct") else 2):
                for episode in range(4):
                    rate = level + (episode - 1.5) * (0 if method in ("random", "sca") else 4)
                    feasible = not (method == "apg" and episode == 3)
                    keys = {"method": method, "run": run, "episode": episode, "n_uavs": n_uavs, "n_slots": 40,
                            "scenario_hash": f"m{n_uavs}"}
                    rows.append({**keys, "status": "ok", "decide_ms": 1.0 + episode, "sensing_ok": episode % 2 == 0,
                                 "feasible": feasible, "sum_rate": rate, "feasible_sum_rate": rate * feasible})
                    bound = level + 20.0 + (0 if method == "sca" else episode)
                    slots += [{**keys, "slot": slot, "bound": bound / 2} for slot in range(2)]
                    slots.append({**keys, "slot": 2, "bound": np.nan})  # the final positions' row
    curves = pd.DataFrame({"method": ["apg", "apg-hybrid", "deeplsc", "ac2"], "run": 0, "episode": 0})
    return pd.DataFrame(rows), pd.DataFrame(slots), curves


def test_performance_profiles_normalise_each_episode_by_random_and_the_oracle():
    episodes, _, _ = synthetic_grid()
    episodes = episodes.assign(feasible_sum_rate=episodes["sum_rate"])  # the profile of raw rates here
    scores = tables.normalised_scores(episodes)
    by = scores.groupby("method")["score"]
    assert np.allclose(by.get_group("sca"), 1.0) and np.allclose(by.get_group("random"), 0.0)
    # ac2 on episode e: (60 + 4 (e − 1.5) − 10) / 100
    expected = sorted((50 + 4 * (e - 1.5)) / 100 for e in range(4))
    assert np.allclose(sorted(set(by.get_group("ac2").round(12))), expected)
    profile = tables.performance_profile(scores, np.array([0.0, 0.45, 0.5, 0.55, 1.0]))
    ac2 = profile[profile["method"] == "ac2"].set_index("tau")["share"]
    assert ac2.to_dict() == {0.0: 1.0, 0.45: 0.75, 0.5: 0.5, 0.55: 0.25, 1.0: 0.0}  # scores .44 .48 .52 .56
    for _, shares in profile.groupby("method")["share"]:
        assert np.all(np.diff(shares.to_numpy()) <= 0)  # a share can only fall as τ rises
    # A failed episode scores 0 (harness §1), below random's level, so it meets no threshold; a scenario without
    # its references drops out.
    failed = episodes.copy()
    failed.loc[(failed["method"] == "ac2") & (failed["episode"] == 0), ["status", "feasible_sum_rate"]] = ["error", 0.0]
    again = tables.performance_profile(tables.normalised_scores(failed), np.array([0.0]))
    assert again.set_index("method").loc["ac2", "share"] == pytest.approx(1 - 4 / 16)
    lonely = episodes[~((episodes["scenario_hash"] == "m3") & (episodes["method"] == "random"))]
    assert set(tables.normalised_scores(lonely)["scenario_hash"]) == {"m2"}


def test_the_gap_decomposition_adds_up_to_the_oracles_lead():
    episodes, slots, _ = synthetic_grid()
    terms = tables.gap_terms(episodes, slots)
    paired = terms[terms["paired"]]
    # harness §6: flights + beams is the oracle's lead on every paired episode, exactly.
    np.testing.assert_allclose(paired["flights"] + paired["beams"], paired["lead"], rtol=0, atol=1e-9)
    np.testing.assert_allclose(paired["lead"], paired["oracle_rate"] - paired["rate"], rtol=0, atol=1e-9)
    apg = terms[(terms["method"] == "apg") & (terms["scenario_hash"] == "m2")].set_index(["run", "episode"])
    assert not apg.loc[(0, 3), "paired"] and np.isnan(apg.loc[(0, 3), "lead"])  # infeasible: counted apart
    # apg on episode 1, run 0: rate 95 − 2 = 93 on a bound of 95 + 20 + 1 = 116; the oracle 110 on 130.
    assert apg.loc[(0, 1), "flights"] == pytest.approx(14.0) and apg.loc[(0, 1), "beams"] == pytest.approx(3.0)
    table = tables.gap_table(episodes, slots).set_index(["n_uavs", "method"])
    assert table.loc[(2, "apg"), ["episodes", "paired", "method_infeasible", "oracle_infeasible"]].tolist() == \
        [8, 6, 2, 0]
    assert table.loc[(2, "apg"), "lead"] == pytest.approx(paired[(paired["method"] == "apg") & (
        paired["scenario_hash"] == "m2")]["lead"].mean())
    assert table.loc[(2, "apg-hybrid"), "beats_oracle"] == 0 and "sca" not in table.index.get_level_values(1)
    # The terms are means over the same paired episodes, so they add up in the table too.
    np.testing.assert_allclose(table["flights"] + table["beams"], table["lead"], atol=1e-9)


def test_rate_against_decision_time_takes_medians_and_per_run_training_time():
    episodes, _, _ = synthetic_grid()
    base = episodes[episodes["scenario_hash"] == "m2"]
    table = tables.decision_table(base, {("m2", "ac2"): 30.0}).set_index("method")
    assert table.loc["ac2", "decide_ms_median"] == pytest.approx(2.5)
    assert table.loc["ac2", "sum_rate_mean"] == pytest.approx(60.0)
    assert table.loc["ac2", "train_s_per_run"] == pytest.approx(15.0)  # 2 runs
    assert table.loc["apg", "feasible_%"] == pytest.approx(75.0)
    # apg's episode 3 (rate 101 in both runs) scores 0: (89 + 93 + 97 + 0) / 4.
    assert table.loc["apg", "feasible_sum_rate_mean"] == pytest.approx(279 / 4)


def test_sample_efficiency_follows_the_val_checkpoints_of_the_smoke_runs(built):
    root, out = built
    curves = data.select(load(root).curves, small_scenario())
    table = pd.read_csv(out / "sample_efficiency.csv")
    assert set(table["method"]) == set(data.LEARNERS) | {"apg"}
    for method, rows in curves[curves["val_sum_rate"].notna()].groupby("method"):
        final = rows[rows["episode"] == rows["episode"].max()]
        last = table[table["method"] == method].sort_values("checkpoint").iloc[-1]
        assert last["val_sum_rate_mean"] == pytest.approx(final["val_sum_rate"].mean())
        assert last["episodes"] == pytest.approx(final["val_after_episodes"].mean())
        assert last["val_sum_rate_min"] <= last["val_sum_rate_mean"] <= last["val_sum_rate_max"]
    gaps = pd.read_csv(out / "gap_decomposition.csv")
    paired = gaps[gaps["paired"] > 0]
    np.testing.assert_allclose(paired["flights"] + paired["beams"], paired["lead"], atol=1e-9)
    assert (gaps["paired"] + gaps["method_infeasible"] <= gaps["episodes"]).all()


def test_the_pairwise_questions_report_both_means_and_the_probability_of_improvement():
    episodes, _, _ = synthetic_grid()
    base = episodes[episodes["scenario_hash"] == "m2"].assign(episode_hash=lambda f: "e" + f["episode"].astype(str))
    table = tables.question_table(base, claims.Bootstrap())
    # Of the questions, only those whose two methods ran.
    assert list(zip(table["a"], table["b"])) == [("apg", "sca-direct"), ("apg-hybrid", "sca-direct"),
                                                 ("sca", "apg-hybrid")]
    row = table.iloc[0]
    assert row["feasible_%_a"] == pytest.approx(75.0) and row["feasible_sum_rate_a"] == pytest.approx(279 / 4)
    assert row["ratio"] == pytest.approx(279 / 4 / 80.0)
    # On episodes 0–2 both of apg's runs beat sca-direct's one (95 + 4 (e − 1.5) against 80 + 4 (e − 1.5)); on
    # episode 3 apg broke a constraint and scores 0, below sca-direct's 86.
    expected = claims.probability_of_improvement(base, "apg", "sca-direct").probability
    assert row["p_a_beats_b"] == pytest.approx(expected) and row["p_a_beats_b"] == pytest.approx(0.75)


def test_the_experience_sweep_scores_every_budget_of_its_units(built, tmp_path):
    root, out = built
    table = pd.read_csv(out / "experience_sweep.csv")
    sweep = data.load_sweep(root, small_scenario())
    assert sorted(table["budget"]) == list(SWEEP_BUDGETS) and set(table["method"]) == {"apg"}
    direct = load(root, "default").episodes.query("method == 'sca-direct'")["feasible_sum_rate"].mean()
    for budget, row in table.set_index("budget").iterrows():
        rows = sweep[sweep["budget"] == budget]
        assert row["runs"] == rows["run"].nunique() == 1 and len(rows) == 2  # smoke: 1 run, 2 eval episodes
        assert row["feasible_sum_rate_mean"] == pytest.approx(rows["feasible_sum_rate"].mean())
        assert row["raw_sum_rate_mean"] == pytest.approx(rows["sum_rate"].mean())
        assert row["simulated_episodes"] >= budget  # APG rolls out whole batches
        assert row["of_sca-direct"] == pytest.approx(row["feasible_sum_rate_mean"] / direct)
    assert table["train_s_per_run"].gt(0).all()
    # A unit copied into a second folder of the sweep is an error naming both, not a doubled run.
    copy = tmp_path / "results"
    shutil.copytree(root / data.EXPERIENCE, copy / data.EXPERIENCE)
    shutil.copytree(copy / data.EXPERIENCE / "sim-4", copy / data.EXPERIENCE / "sim-4-again")
    with pytest.raises(ConfigError, match="sim-4-again.* both hold apg run 0 at 4 simulated episodes|"
                                          "sim-4/.* both hold apg run 0 at 4 simulated episodes"):
        data.load_sweep(copy, small_scenario())


def test_a_learner_saturates_at_the_least_budget_within_ten_per_cent_of_its_best():
    experience = pd.DataFrame({"method": ["a"] * 3 + ["b"] * 2, "budget": [300, 3000, 30000, 300, 3000],
                               "feasible_sum_rate_mean": [10.0, 95.0, 100.0, 0.0, 0.0],
                               "raw_sum_rate_mean": [50.0, 40.0, 45.0, 5.0, 9.0]})
    table = tables.saturation_table(experience).set_index("method")
    assert (table.loc["a", "best_feasible_budget"], table.loc["a", "feasible_90%_budget"]) == (30000, 3000)
    assert (table.loc["a", "best_raw_budget"], table.loc["a", "raw_90%_budget"]) == (300, 300)
    assert np.isnan(table.loc["b", "feasible_90%_budget"])  # never feasible: nothing saturates
    assert table.loc["b", "raw_90%_budget"] == 3000 and table.loc["b", "top_budget"] == 3000
