"""Tables from hand-written records: cell values, marks, significance, the checked-in
renderings, incomplete rows; the GT-pixel heatmap against the corpus' label histogram."""
import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from analysis import tables
from experiments import CATALOGUE
from g2p.experiment import manifest, read_manifest, write_manifests

GOLDEN = Path(__file__).resolve().parent / "golden"
ROWS = {  # row -> dataset -> per-episode (success, spl, ne, oracle_success, ndtw)
    "full": {"embedded_r2r": [(1, 0.9, 1.0, 1, 0.8), (1, 0.7, 2.0, 1, 0.6), (0, 0.0, 5.0, 1, 0.4), (1, 0.8, 1.5, 1, 0.7)],
             "embedded_rxr": [(1, 0.5, 2.0, 1, 0.5), (0, 0.0, 6.0, 0, 0.2), (0, 0.0, 7.0, 0, 0.1), (1, 0.6, 1.0, 1, 0.6)]},
    "no_angular": {"embedded_r2r": [(0, 0.0, 4.0, 1, 0.5), (1, 0.6, 2.0, 1, 0.6), (0, 0.0, 6.0, 0, 0.3), (1, 0.4, 2.5, 1, 0.5)],
                   "embedded_rxr": [(1, 0.4, 2.0, 1, 0.4), (0, 0.0, 6.5, 0, 0.2), (0, 0.0, 8.0, 0, 0.1), (0, 0.0, 4.0, 1, 0.3)]},
}


def write_eval(out: Path, episodes: list[tuple], complete: bool = True, provenance: dict | None = None) -> None:
    """An evaluation folder as g2p.evaluate leaves it, from (success, spl, ne, os, ndtw) tuples
    (NE = inf: an unreachable goal); 1 parse failure per 10 calls answered by the parse fallback."""
    table = pd.DataFrame([{"episode_id": f"ep{i}", "success": float(s), "spl": spl, "ne": ne, "oracle_success": float(o),
                           "ndtw": nd, "calls": 10.0 + i, "calls_forward": 5.0 + i, "policy_s": 0.5}
                          for i, (s, spl, ne, o, nd) in enumerate(episodes)])
    (out / "records").mkdir(parents=True)
    for _, r in table.iterrows():
        pd.DataFrame([r]).to_parquet(out / "records" / f"{r.episode_id}.parquet", index=False)
    if complete:
        table.to_parquet(out / "records.parquet", index=False)
    failures = int(table.calls.sum() // 10)
    (out / "summary.json").write_text(json.dumps({"complete": complete, "episodes": len(episodes),
                                                  "expected": len(episodes) + (0 if complete else 1),
                                                  "parse_failure_rate": failures / table.calls.sum(),
                                                  "fallbacks": {"parse": failures},
                                                  "unreachable": int((~np.isfinite(table["ne"].to_numpy(float))).sum())}))
    if provenance is not None:
        (out / "provenance.json").write_text(json.dumps(provenance))


def write_manifest(runs: Path, experiment: str, rows: list[dict], scale: str = "smoke") -> None:
    """The manifest the sweep would write for ``experiment`` (its experiments/*.yaml) and these rows."""
    exp = next(e for e in CATALOGUE if e.name == experiment)
    write_manifests({experiment: manifest(exp, scale, [], [], [0], rows)}, runs)


def write_runs(runs: Path, rows=ROWS, incomplete: tuple = (), experiment="table3b_components",
               provenance=lambda row, dataset: None) -> None:
    manifest = []
    for row, by_dataset in rows.items():
        for dataset, episodes in by_dataset.items():
            ev, tr = runs / "eval" / f"{dataset}-{row}", runs / "train" / f"{dataset}-{row}"
            write_eval(ev, episodes if (row, dataset) not in incomplete else episodes[:-1],
                       complete=(row, dataset) not in incomplete, provenance=provenance(row, dataset))
            tr.mkdir(parents=True)
            (tr / "train_record.json").write_text(json.dumps({"device_hours": 0.25}))
            manifest.append({"dataset": dataset, "row": row, "model": "tiny", "train": "t", "train_out": str(tr),
                             "eval": "e", "eval_out": str(ev)})
    write_manifest(runs, experiment, manifest)


def _table(runs: Path, experiment: str = "table3b_components", **kw) -> tables.Table:
    m = read_manifest(runs / "experiments" / f"{experiment}-smoke.json")
    episodes, rows = tables.load(m)
    return tables.build(m["exp"], episodes, rows, tables.paper_numbers(), "smoke", **kw)


def test_cells_marks_and_significance(tmp_path):
    write_runs(tmp_path)
    t = _table(tmp_path)
    (title, published), (ours_title, ours) = t.blocks
    assert title == "published in the paper" and ours_title == "ours (scale=smoke)"
    assert [line.label for line in published][:2] == ["Full Model (Ours)", "w/o Angular Loss"]
    assert published[0].cells[0].value == 54.1 and published[0].cells[0].rank == 2  # the paper: 54.2 is best
    full, no_angular = ours[0], ours[1]
    assert [line.label for line in ours] == ["Full Model [tiny]", "w/o Angular Loss [tiny]", "w/o Numeric Loss [tiny]",
                                             "w/o Directive Embedding [tiny]", "w/o Trajectory Embedding [tiny]"]
    assert full.cells[0].value == pytest.approx(75.0) and full.cells[1].value == pytest.approx(60.0)  # SR, SPL R2R
    assert no_angular.cells[0].value == pytest.approx(50.0) and no_angular.cells[3].value == pytest.approx(10.0)
    assert full.cells[0].rank == 1 and no_angular.cells[0].rank == 2
    lo, hi = full.cells[0].ci
    assert 0 <= lo <= 75.0 <= hi <= 100
    assert not full.cells[0].significant  # the reference row is never tested against itself
    assert not no_angular.cells[0].significant  # 4 episodes: nothing is significant at p < 0.05
    assert all(c.note == "not run" for c in ours[2].cells)  # rows the manifest lacks say so


def test_paired_test_detects_a_consistent_difference():
    from g2p.metrics import paired_p_value

    a, b = np.ones(30), np.zeros(30)
    assert paired_p_value(a, b) < 0.001 and paired_p_value(a, a) == 1.0
    rng = np.random.default_rng(0)
    x = rng.random(200)
    assert paired_p_value(x, x[::-1]) > 0.05


def test_renderings_equal_the_checked_in_tables(tmp_path):
    write_runs(tmp_path)
    t = _table(tmp_path)
    assert tables.markdown(t) == (GOLDEN / "table3b.md").read_text()
    assert tables.latex(t) == (GOLDEN / "table3b.tex").read_text()
    assert "<b>75.0" in tables.html(t)


def test_incomplete_row_is_shown_with_its_count_never_as_a_number(tmp_path):
    write_runs(tmp_path, incomplete=(("no_angular", "embedded_rxr"),))
    t = _table(tmp_path)
    row = t.blocks[1][1][1]
    assert row.cells[0].value == pytest.approx(50.0)  # R2R is complete
    assert [c.note for c in row.cells[2:]] == ["incomplete 3/4"] * 2 and row.cells[2].value is None
    assert "incomplete 3/4" in tables.markdown(t)


def test_heatmap_counts_equal_the_label_histogram(corpus):
    from analysis.heatmaps import clipped, gt_pixel_counts

    index = pd.read_parquet(corpus.root / "index.parquet")
    counts = gt_pixel_counts(index[["rgb_x", "rgb_y"]].to_numpy())
    rgb = index[np.isfinite(index.rgb_x)]
    hist, _, _ = np.histogram2d(rgb.rgb_y, rgb.rgb_x, bins=256, range=[[0, 256], [0, 256]])
    assert counts.sum() == len(rgb) > 0 and np.array_equal(counts, hist.astype(np.int64))
    for pct in (99.5, 98.0):
        assert np.array_equal(clipped(counts, pct), np.minimum(counts, np.percentile(counts[counts > 0], pct)))


def _provenance(turn_deg: float) -> dict:
    return {"dataset": "embedded_r2r", "dataset_version": "abc", "split": "val_unseen", "role": None,
            "episode_ids_sha256": "f00", "episodes": 4, "sim": {"name": "embedded", "forward_step": 0.25,
                                                                "turn_deg": turn_deg, "success_distance": 3.0}}


def test_rows_differing_in_turn_angle_are_refused_unless_asked_and_then_marked(tmp_path):
    write_runs(tmp_path, provenance=lambda row, dataset: _provenance(30.0 if row == "no_angular" else 15.0))
    with pytest.raises(tables.IncomparableRows, match=r"'no_angular'.*\(sim\.turn_deg: 15\.0 vs 30\.0\).*--mixed"):
        _table(tmp_path)
    t = _table(tmp_path, allow_mixed=True)
    labels = [line.label for line in t.blocks[1][1]]
    assert labels[0] == "Full Model [tiny]"
    assert labels[1] == "w/o Angular Loss [tiny] ‡ (R2R: sim.turn_deg: 15.0 vs 30.0; RxR: sim.turn_deg: 15.0 vs 30.0)"
    assert "‡" in tables.markdown(t) and r"$\ddagger$" in tables.latex(t)


def test_a_row_decoded_by_the_region_rule_says_so_in_its_label(tmp_path):
    write_runs(tmp_path)
    params = {"checkpoint": "x", "constrained": True, "decode": "region", "stop_threshold": 0.15,
              "turn_threshold": 0.5, "digits": "mean"}
    for dataset in ("embedded_r2r", "embedded_rxr"):
        (tmp_path / "eval" / f"{dataset}-no_angular" / "eval.json").write_text(
            json.dumps({"config": {"policy": {"name": "vlm", "params": params}}}))
        (tmp_path / "eval" / f"{dataset}-full" / "eval.json").write_text(
            json.dumps({"config": {"policy": {"name": "vlm", "params": {**params, "decode": "greedy"}}}}))
    labels = [line.label for line in _table(tmp_path).blocks[1][1]]
    assert labels[:2] == ["Full Model [tiny]", "w/o Angular Loss [tiny] (region decoding: STOP at p >= 0.15, turns at "
                                               "0.5, mean digits)"]
    assert not any("decoding" in label for label in labels[2:])  # rows that did not run
    (tmp_path / "eval" / "embedded_r2r-no_angular" / "eval.json").write_text(
        json.dumps({"config": {"policy": {"name": "vlm", "params": {**params, "turns": "pooled"}}}}))
    assert "turns at 0.5 pooled, mean digits" in [line.label for line in _table(tmp_path).blocks[1][1]][1]
    for dataset in ("embedded_r2r", "embedded_rxr"):  # a threshold chosen on val_seen (g2p.tune) names the split
        (tmp_path / "eval" / f"{dataset}-no_angular" / "provenance.json").write_text(json.dumps({"tuning": {
            "key": "policy.params.stop_threshold", "split": "val_seen", "chosen": 0.15,
            "candidates": [{"value": 0.2, "score": 0.1}, {"value": 0.15, "score": 0.2}]}}))
    assert [line.label for line in _table(tmp_path).blocks[1][1]][1].endswith(
        "mean digits; stop_threshold chosen on val_seen among 0.2, 0.15)")


def test_unreachable_goal_gives_finite_values_and_a_visible_count(tmp_path):
    rows = {"t5": {"embedded_r2r": [(1, 0.9, 1.0, 1, 0.8), (0, 0.0, float("inf"), 0, 0.0), (1, 0.5, 2.0, 1, 0.6)]}}
    write_runs(tmp_path, rows, experiment="horizon")
    t = _table(tmp_path, "horizon")
    ours = t.blocks[1][1][2]  # t=5
    assert ours.label == "t=5 [tiny]"
    ne = ours.cells[0]
    assert ne.value == pytest.approx(1.5) and np.isfinite(ne.ci).all()  # NE over the reachable episodes
    assert ours.cells[2].value == pytest.approx(200 / 3)  # SR over all three: the unreachable one failed
    assert "unreachable 1" in ours.checks and "parse 9.1%" in ours.checks  # 3 of 33 calls
    assert "unreachable 1" in tables.markdown(t)


def _tuned(score: float) -> dict:
    """An evaluation's provenance after g2p.tune chose its STOP threshold on val_seen, where the
    chosen value scored ``score``."""
    return {"tuning": {"key": "policy.params.stop_threshold", "split": "val_seen", "metric": "success", "chosen": 0.05,
                       "candidates": [{"value": 0.08, "score": 0.9}, {"value": 0.05, "score": score}]}}


def test_seeds_pool_into_mean_and_ci_and_a_best_of_n_row_says_so(tmp_path):
    sr = {0: [1, 0, 0, 0], 1: [1, 1, 0, 0], 2: [1, 1, 1, 0]}  # SR 25, 50, 75 %: pooled 50 %
    val_seen = {0: 0.3, 1: 0.6, 2: 0.6}  # the chosen threshold's val_seen SR: seed 1 best (tied, the lowest seed)
    manifest = []
    for seed, successes in sr.items():
        ev = tmp_path / "eval" / f"s{seed}"
        write_eval(ev, [(s, 0.5 * s, 1.0, s, 0.5) for s in successes], provenance=_tuned(val_seen[seed]))
        manifest.append({"dataset": "embedded_r2r", "row": "full", "model": "tiny", "seed": seed,
                         "train_out": str(tmp_path / "train"), "eval_out": str(ev)})
    ev = tmp_path / "eval" / "untrained"  # a row without a training of its own (as a baseline's): no seeds to pool
    write_eval(ev, [(0, 0.0, 5.0, 0, 0.1)] * 4)
    manifest.append({"dataset": "embedded_r2r", "row": "no_angular", "model": "tiny", "seed": 0, "train_out": None,
                     "eval_out": str(ev)})
    write_manifest(tmp_path, "table3b_components", manifest)
    mean = _table(tmp_path).blocks[1][1][0]
    tuned = " (stop_threshold chosen on val_seen among 0.08, 0.05)"  # what the label says of the tuning
    assert mean.label == "Full Model [tiny, 3 seeds]" + tuned and mean.cells[0].value == pytest.approx(50.0)
    lo, hi = mean.cells[0].ci
    assert lo < 50.0 < hi and hi - lo > 20  # seeds disagree: the interval says so
    note = tables.markdown(_table(tmp_path)).strip().splitlines()[-1]
    assert "over its seeds, then their episodes" in note and "row of one seed" not in note
    best_table = _table(tmp_path, best_of_seeds=True)
    best = best_table.blocks[1][1][0]  # seed 1, chosen on val_seen: not seed 2, the best on the reported split
    assert best.label == "Full Model [tiny, best of 3 seeds on val_seen]" + tuned and best.cells[0].value == pytest.approx(50.0)
    note = tables.markdown(best_table).strip().splitlines()[-1]  # one seed's episodes: its interval says nothing of seeds
    assert "over its seeds" not in note and "A trained row of one seed: its interval leaves out" in note

    (tmp_path / "eval" / "s2" / "provenance.json").unlink()  # a seed that ran on no other split: nothing to choose by
    unchosen = _table(tmp_path, best_of_seeds=True)
    line = unchosen.blocks[1][1][0]
    assert line.label == "Full Model [tiny, 3 seeds (none chosen: no val_seen score, tune.*)]" + tuned
    assert line.cells[0].value == pytest.approx(50.0) and unchosen.seeds == {3}  # the mean over the three


# --- the Claims section ------------------------------------------------------------------------
def test_claim_verdicts_from_records(tmp_path):
    """full beats no_angular on 30 of 30 R2R episodes (reproduced), ties on RxR (inconclusive);
    a claim whose rows are missing says not run; ViKeyMem's images per sample are compared."""
    from analysis.claims import Claim, verdict, verdicts

    won = [(1, 0.8, 1.0, 1, 0.7)] * 30
    lost = [(0, 0.0, 5.0, 0, 0.2)] * 30
    write_runs(tmp_path, rows={"full": {"embedded_r2r": won, "embedded_rxr": won[:10]},
                               "no_angular": {"embedded_r2r": lost, "embedded_rxr": won[:10]}})
    m = read_manifest(tmp_path / "experiments" / "table3b_components-smoke.json")
    claims = [Claim("table3b_components", "full", "no_angular", "success", "greater", "angular loss helps"),
              Claim("table3b_components", "no_angular", "full", "success", "greater", "the reverse"),
              Claim("table3b_components", "full", "no_numeric", "success", "greater", "numeric loss helps"),
              Claim("horizon", "t5", "t1", "success", "greater", "t=5 beats t=1")]
    v = verdicts({("table3b_components", "smoke"): m}, "smoke", claims)
    got = {(r.claim, r.dataset): r for r in v.itertuples()}
    assert got["angular loss helps", "r2r"].verdict == "reproduced" and got["angular loss helps", "r2r"].diff == 1.0
    assert got["angular loss helps", "r2r"].p < 0.001 and got["angular loss helps", "r2r"].n == 30
    assert got["angular loss helps", "r2r"].seeds == 1 and got["numeric loss helps", "r2r"].seeds == 0  # one seed each
    assert got["angular loss helps", "rxr"].verdict == "inconclusive at this power"  # identical rows
    assert got["the reverse", "r2r"].verdict == "contradicted"
    assert got["numeric loss helps", "r2r"].verdict == "not run" and got["t=5 beats t=1", "-"].verdict == "not run"
    assert verdict(0.2, 0.5, "equal") == "reproduced" and verdict(0.2, 0.01, "equal") == "contradicted"
    assert verdict(-0.3, None, "less") == "as claimed (one number per run: no test)"
    with pytest.raises(ValueError, match="relation 'bigger'"):
        Claim("x", "a", "b", "success", "bigger", "typo")


def test_the_claims_section_says_a_one_seed_verdict_compares_models_not_recipes(tmp_path):
    from analysis.__main__ import ONE_SEED, Context, claims_section

    write_runs(tmp_path)  # one training seed per row
    m = read_manifest(tmp_path / "experiments" / "table3b_components-smoke.json")
    html = claims_section([m], Context(tmp_path, tmp_path / "reports", tables.paper_numbers()))
    assert "1 seed)" in html and ONE_SEED in html
    lines = pd.read_csv(tmp_path / "reports" / "claims_smoke.csv")
    assert set(lines[lines.verdict != "not run"].seeds) == {1}


def test_every_claim_names_rows_its_experiment_has():
    from analysis.claims import load_claims

    rows = {e.name: set(e.rows) for e in CATALOGUE}
    for c in load_claims():
        assert {c.a, c.b} <= rows[c.experiment], c


def test_the_learning_curves_caption_and_legend_fit_inside_their_figure(tmp_path, monkeypatch):
    import analysis.figures as figures

    kept = []
    monkeypatch.setattr(figures, "_save", lambda fig, stem: kept.append(fig))  # the figure, not closed
    record = {"loss_curve": [{"step": 0, "loss": 2.0}, {"step": 10, "loss": 1.0}],
              "heldout": [{"step": 0, "coord_err": 300.0, "region_acc": 0.2}],
              "heldout_baseline": {"coord_err": 180.0, "region_acc": 0.7}}
    long = "readouts + five DAgger rounds, STOP share 0.1087, turns at 0.5 (section 39's T5a recipe) [tiny, embedded_r2r]"
    figures.learning_curves({long: record}, tmp_path / "curves")  # cpu_recipe's row label, 112 characters
    fig = kept[0]
    fig.canvas.draw()
    page = fig.bbox
    for box in (fig._suptitle.get_window_extent(), fig.axes[0].get_legend().get_window_extent()):  # in pixels
        assert page.x0 <= box.x0 and box.x1 <= page.x1 and page.y0 <= box.y0 and box.y1 <= page.y1  # nothing cut off


def test_learning_curves_name_the_rows_that_end_no_better_than_the_constant(tmp_path):
    from analysis.__main__ import Context, learning_section

    write_runs(tmp_path)
    base = {"region": "RGB", "coord": [490.0, 703.0], "region_acc": 0.71, "coord_err": 180.0}
    for row, last in (("full", 150.0), ("no_angular", 190.0)):
        for rec in tmp_path.glob(f"train/*-{row}/train_record.json"):
            rec.write_text(json.dumps({"device_hours": 0.25, "heldout_baseline": base,
                                       "loss_curve": [{"step": 10, "loss": 2.0}, {"step": 20, "loss": 1.5}],
                                       "heldout": [{"step": 0, "region_acc": 0.1, "coord_err": 500.0},
                                                   {"step": 20, "region_acc": 0.7, "coord_err": last}]}))
    m = read_manifest(tmp_path / "experiments" / "table3b_components-smoke.json")
    out = learning_section(m, Context(tmp_path, tmp_path / "reports", tables.paper_numbers()))
    assert (tmp_path / "reports" / "learning_table3b_components_smoke.png").exists()
    worse = out.split("No better than the constant answer at the end of training:</b>")[1].split("</p>")[0]
    assert "w/o Angular Loss [tiny, embedded_r2r]" in worse and "Full Model" not in worse
    assert "Checkpoint curves" not in out  # no watch=true evaluations yet
    folder = next(tmp_path.glob("train/*-full")) / "watch" / "val_unseen-t5-original"
    for step, sr in ((10, 0.0), (20, 0.5)):  # two watched checkpoints (g2p.watch.curve reads complete summaries)
        (folder / f"step-{step:07d}").mkdir(parents=True)
        (folder / f"step-{step:07d}" / "summary.json").write_text(json.dumps(
            {"complete": True, "episodes": 2, "success": {"mean": sr}, "spl": {"mean": sr / 2},
             "parse_failure_rate": 0.0}))
    (folder / "step-0000030").mkdir()  # a point still running: not drawn
    out = learning_section(m, Context(tmp_path, tmp_path / "reports", tables.paper_numbers()))
    assert (tmp_path / "reports" / "checkpoints_table3b_components_smoke.png").exists()
    assert "Checkpoint curves (watch=true)" in out and "fixed subset of 2 episodes" in out


def _untrained(runs: Path, row: str, model: str) -> Path:
    """Rewrite write_runs' table3b manifest so that ``row`` trains nothing, as a reference policy's row does
    (no train stage; the manifest names it ``model``); returns the manifest's path."""
    path = runs / "experiments" / "table3b_components-smoke.json"
    rows = [dict(r, model=model, train=None, train_out=None) if r["row"] == row else r for r in read_manifest(path)["rows"]]
    write_manifest(runs, "table3b_components", rows)
    return path


def test_a_table_with_an_untrained_row_lists_every_run_folder_once(tmp_path):
    """A reference policy's row trains nothing (train_out None); pandas 3 reads that missing str as NaN in the
    rows' frame, and the table's provenance line must skip it, not crash (section 40's cpu_recipe report did)."""
    from analysis.__main__ import Context, table_section

    write_runs(tmp_path)
    path = _untrained(tmp_path, "no_angular", model="tiny")
    out = table_section(read_manifest(path), Context(tmp_path, tmp_path / "reports", tables.paper_numbers()))
    listed = out.split("run folder(s)")[-1]
    assert "6 run folder(s)" in out and "nan" not in listed  # 4 evaluations, 2 trainings of the trained row
    for dataset in ("embedded_r2r", "embedded_rxr"):
        assert f"<code>eval/{dataset}-no_angular</code>" in listed and f"<code>train/{dataset}-full</code>" in listed
        assert f"train/{dataset}-no_angular" not in listed


def test_a_reference_policys_row_is_one_line_tested_against_the_trained_reference_row(tmp_path):
    """A row that trains nothing is named after its policy in the manifest (model "random"): the table shows it
    once, not crossed with the trained model's rows, and tests it against the reference row of the trained model
    (30 episodes: all successes against all failures, paired p < 0.001)."""
    runs = {"full": {"embedded_r2r": [(1, 0.8, 1.0, 1, 0.7)] * 30},
            "no_angular": {"embedded_r2r": [(0, 0.0, 6.0, 0, 0.2)] * 30}}
    write_runs(tmp_path, rows=runs)
    _untrained(tmp_path, "no_angular", model="random")
    ours = _table(tmp_path).blocks[1][1]
    assert [line.label for line in ours] == ["Full Model [tiny]", "w/o Numeric Loss [tiny]",  # model by model
                                             "w/o Directive Embedding [tiny]", "w/o Trajectory Embedding [tiny]",
                                             "w/o Angular Loss [random]"]
    assert ours[4].cells[0].value == 0.0 and ours[4].cells[0].significant  # SR, against Full Model [tiny]
    assert ours[0].cells[0].value == pytest.approx(100.0) and not ours[0].cells[0].significant
    assert all(c.note == "not run" for line in ours[1:4] for c in line.cells)  # rows the manifest lacks: once each


def _two_seed_runs(runs: Path, seeds_of_random: tuple[int, ...]) -> None:
    """table3b with the full model trained at seeds 0 and 1 (30 successes each, STOP thresholds set per model:
    0.03 and 0.04) and "no_angular" as a reference policy's row: one evaluation (10 of 30 successes) that the
    manifest lists under ``seeds_of_random``, as the sweep lists an untrained row under every seed."""
    rows, rule = [], {"decode": "region", "turn_threshold": 0.5, "turns": "pooled", "digits": "mean"}
    for seed, stop in ((0, 0.03), (1, 0.04)):
        ev = runs / "eval" / f"full-{seed}"
        write_eval(ev, [(1, 0.8, 1.0, 1, 0.7)] * 30)
        (ev / "eval.json").write_text(json.dumps({"config": {"policy": {"params": dict(rule, stop_threshold=stop)}}}))
        rows.append({"dataset": "embedded_r2r", "row": "full", "model": "tiny", "seed": seed, "train": "t",
                     "train_out": str(runs / "train" / f"full-{seed}"), "eval": "e", "eval_out": str(ev)})
    write_eval(runs / "eval" / "random", [(1, 0.8, 1.0, 1, 0.7)] * 10 + [(0, 0.0, 6.0, 0, 0.2)] * 20)
    rows += [{"dataset": "embedded_r2r", "row": "no_angular", "model": "random", "seed": seed, "train": None,
              "train_out": None, "eval": "r", "eval_out": str(runs / "eval" / "random")} for seed in seeds_of_random]
    write_manifest(runs, "table3b_components", rows)


def test_a_reference_policys_one_evaluation_listed_under_every_seed_counts_once(tmp_path):
    """The sweep lists an untrained row's one evaluation under each seed (section 41's cpu_recipe report showed
    random as "2 seeds", its interval narrowed by reading its records twice): its line is the same as when
    listed once, it is tested against both seeds of the reference row, and the reference row's label gives
    each seed's decoding rule once."""
    (tmp_path / "a").mkdir(), (tmp_path / "b").mkdir()
    _two_seed_runs(tmp_path / "a", seeds_of_random=(0, 1))
    _two_seed_runs(tmp_path / "b", seeds_of_random=(0,))
    twice, once = (_table(tmp_path / d, resamples=200).blocks[1][1] for d in ("a", "b"))
    full, random = twice[0], twice[-1]
    assert random.label == once[-1].label == "w/o Angular Loss [random]"  # no "2 seeds"
    assert random.cells[0].value == pytest.approx(100 / 3) and random.cells[0].ci == once[-1].cells[0].ci
    assert random.cells[0].significant  # 60 pairs against the full model's two seeds, 40 of them differing
    assert full.label.startswith("Full Model [tiny, 2 seeds] (seed 0: region decoding: STOP at p >= 0.03, turns at "
                                 "0.5 pooled, mean digits; seed 1: region decoding: STOP at p >= 0.04,")
    assert full.label.count("region decoding") == 2
