"""``python -m analysis [--runs DIR] [--out DIR]``: regenerate ``reports/`` from what is on disk.

For every experiment manifest the sweep wrote (``{runs}/experiments/{name}-{scale}.json``):
the tables (``analysis/tables.py``: Markdown, LaTeX, HTML), the figures (GT-pixel heatmaps,
training efficiency, qualitative episodes, ViKeyMem rows; PNG + PDF), and ``index.html``
linking all of it, stating for each artefact which runs, which scale and which commit
produced it. Nothing is simulated or trained here; an artefact whose runs are missing or
incomplete says so.
"""
from __future__ import annotations

import argparse
import html
import json
import os
import shutil
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from contextlib import nullcontext
from dataclasses import dataclass, field
from datetime import datetime, timezone
from multiprocessing import get_context
from pathlib import Path

import pandas as pd

from analysis import claims, figures, tables
from analysis.heatmaps import write_heatmaps
from g2p.store import atomic_write, git_commit
from g2p.experiment import read_manifest
from g2p.watch import curve as watch_curve

ROOT = Path(__file__).resolve().parent.parent
REPORTS = ROOT / "reports"


def _provenance(rows: list[dict], scale: str, runs: Path) -> str:
    """One line naming the runs behind an artefact, their scale and the commits that made them. A row that trained
    nothing has no ``train_out`` (None in a manifest, NaN in a pandas 3 frame of rows): only folder names count."""
    outs = sorted({str(Path(r[k]).relative_to(runs)) if Path(r[k]).is_relative_to(runs) else r[k]
                   for r in rows for k in ("eval_out", "train_out", "data_out") if isinstance(r.get(k), str) and r[k]})
    commits = sorted({c for r in rows for c in r.get("commits", [])}) or ["(no job records)"]
    listing = "".join(f"<li><code>{html.escape(o)}</code></li>" for o in outs)
    return (f"<details><summary>scale <b>{html.escape(scale)}</b>; made by commit(s) "
            f"<code>{html.escape(', '.join(commits))}</code>; {len(outs)} run folder(s)</summary><ul>{listing}</ul></details>")


@dataclass(frozen=True)
class Context:
    runs: Path
    out: Path
    paper: pd.DataFrame
    mixed: bool = False
    best_of_seeds: bool = False
    loaded: dict = field(default_factory=dict)  # (experiment, scale) -> tables.load's frames, read once

    def load(self, m: dict) -> tuple[pd.DataFrame, pd.DataFrame]:
        """An experiment's records (:func:`analysis.tables.load`), read once for its table and the Claims."""
        key = (m["experiment"], m["scale"])
        if key not in self.loaded:
            self.loaded[key] = tables.load(m)
        return self.loaded[key]


def table_section(m: dict, ctx: Context) -> str:
    """An experiment with a ``table:``: Markdown, LaTeX and HTML files, the HTML inline."""
    scale, spec = m["scale"], m["exp"].table
    episodes, rows = ctx.load(m)
    t = tables.build(m["exp"], episodes, rows, ctx.paper, scale, allow_mixed=ctx.mixed,
                     best_of_seeds=ctx.best_of_seeds)
    stem = ctx.out / f"{spec.name}_{scale}"
    for ext, render in (("md", tables.markdown), ("tex", tables.latex), ("html", tables.html)):
        atomic_write(stem.with_suffix(f".{ext}"), lambda p, r=render: p.write_text(r(t)))
    links = " · ".join(f"<a href='{stem.name}.{e}'>{e}</a>" for e in ("md", "tex", "html"))
    return (tables.html(t) + f"<p>{links}</p>" + learning_section(m, ctx) + videos_section(m, ctx)
            + _provenance(t.provenance, scale, ctx.runs))


def videos_section(m: dict, ctx: Context) -> str:
    """Each table row's episode videos (:mod:`g2p.video`), the first frame as a thumbnail linking
    to the MP4; both copied next to the report."""
    lines, seen = [], set()
    for r in m["rows"]:
        if r["eval_out"] in seen:
            continue
        seen.add(r["eval_out"])
        found = sorted((Path(r["eval_out"]) / "videos").glob("*.mp4"))
        if not found:
            continue
        cells = []
        for mp4 in found:
            if not mp4.with_suffix(".png").exists():
                continue
            dest = ctx.out / "videos" / f"{m['exp'].name}_{m['scale']}_{r['dataset']}_{r['row']}_{r['model']}_{mp4.stem}.mp4"
            dest.parent.mkdir(parents=True, exist_ok=True)
            for twin in (mp4, mp4.with_suffix(".png")):
                shutil.copyfile(twin, dest.with_suffix(twin.suffix))
            cells.append(f"<a href='videos/{dest.name}'><img src='videos/{dest.stem}.png' width='320' "
                         f"title='episode {html.escape(mp4.stem)}'></a>")
        label = m["exp"].rows[r["row"]].label
        lines.append(f"<p>{html.escape(label)} [{html.escape(r['model'])}, {html.escape(r['dataset'])}]: "
                     f"{len(cells)} episode video(s)<br>{''.join(cells)}</p>")
    return f"<h4>Episode videos (click a frame)</h4>{''.join(lines)}" if lines else ""


def learning_section(m: dict, ctx: Context) -> str:
    """Every trained row's held-out learning curve (one figure) and, where ``watch=true``
    evaluated its checkpoints (:mod:`g2p.watch`), SR / SPL / parse failures against step."""
    runs, watched, seen = {}, {}, set()
    for r in m["rows"]:  # one curve per trained model (the horizon rows share one)
        if not r.get("train_out") or r["train_out"] in seen:
            continue
        seen.add(r["train_out"])
        label = f"{m['exp'].rows[r['row']].label} [{r['model']}, {r['dataset']}]"
        record = Path(r["train_out"]) / "train_record.json"
        rec = json.loads(record.read_text()) if record.exists() else {}
        if rec.get("heldout"):
            runs[label] = rec
        for folder in sorted((Path(r["train_out"]) / "watch").glob("*")):
            if points := watch_curve(folder):
                watched[f"{label} {folder.name}"] = {"loss_curve": rec.get("loss_curve"), "points": points}
    parts = []
    if runs:
        stem = ctx.out / f"learning_{m['exp'].name}_{m['scale']}"
        figures.learning_curves(runs, stem)
        worse = [label for label, rec in runs.items() if not _beats_baseline(rec)]
        verdict = (f"<p><b>No better than the constant answer at the end of training:</b> "
                   f"{html.escape(', '.join(worse))}.</p>" if worse
                   else "<p>Every trained row ends better than the constant answer on val_seen.</p>")
        parts.append(f"<h4>Learning curves (held-out val_seen)</h4><img src='{stem.name}.png' width='900'>"
                     f"<p><a href='{stem.name}.pdf'>pdf</a></p>{verdict}")
    if watched:
        stem = ctx.out / f"checkpoints_{m['exp'].name}_{m['scale']}"
        figures.checkpoint_curves(watched, stem)
        sizes = sorted({p["episodes"] for run in watched.values() for p in run["points"]})
        parts.append(f"<h4>Checkpoint curves (watch=true)</h4><img src='{stem.name}.png' width='1000'>"
                     f"<p><a href='{stem.name}.pdf'>pdf</a>; each checkpoint on a fixed subset of "
                     f"{'/'.join(map(str, sizes))} episodes (not the table's split).</p>")
    return "".join(parts)


def _beats_baseline(rec: dict) -> bool:
    """The last held-out point is better than the constant answer in coordinate error (pixel
    answers) or region accuracy (action answers)."""
    last, base = rec["heldout"][-1], rec.get("heldout_baseline") or {}
    if last.get("coord_err") is not None and base.get("coord_err") is not None:
        return last["coord_err"] < base["coord_err"]
    return last["region_acc"] > base.get("region_acc", 1.0)


def training_efficiency_section(m: dict, ctx: Context) -> str:
    scale = m["scale"]
    episodes, rows = ctx.load(m)
    points = []
    for _, r in rows.iterrows() if len(rows) else ():
        if r.dataset == "r2r" and r.complete and pd.notna(r.get("device_hours")):
            mine = episodes[(episodes.row == r.row) & (episodes.model == r.model) & (episodes.dataset == "r2r")]
            points.append({"label": f"ours [{r.model}]", "model": r.model, "device_hours": r.device_hours,
                           "success": 100 * mine.success.mean()})
    pub = ctx.paper[ctx.paper.table == "training_efficiency"].pivot_table(index=["label", "size"], columns="metric",
                                                                          values="value").reset_index()
    stem = ctx.out / f"training_efficiency_{scale}"
    figures.training_efficiency(pd.DataFrame(points, columns=["label", "model", "device_hours", "success"]), pub, stem)
    return (f"<img src='{stem.name}.png' width='600'><p><a href='{stem.name}.pdf'>pdf</a>; {len(points)} of our runs "
            f"(R2R-like), published point from the paper's text.</p>"
            + _provenance(rows.to_dict("records") if len(rows) else [], scale, ctx.runs))


def corpus_section(manifest: dict, runs: Path, scale: str, figure) -> str:
    """One figure per dataset from its train corpus: ``figure(corpus, manifest_row) -> html``."""
    parts = []
    for r in manifest["rows"]:
        corpus = Path(r["data_out"]) / "corpus" / "train"
        if not (corpus / "index.parquet").exists():
            parts.append(f"<p>{html.escape(r['dataset'])}: corpus not built yet.</p>")
            continue
        parts.append(f"<h4>{html.escape(r['dataset'])}</h4>" + figure(corpus, r))
    return "".join(parts) + _provenance(manifest["rows"], scale, runs)


def heatmap_figure(out: Path, scale: str):
    def figure(corpus: Path, r: dict) -> str:
        stem = out / f"gt_pixel_heatmap_{r['dataset']}_{scale}"
        prov = write_heatmaps(corpus, stem, f"{r['dataset']} ({scale}) train corpus")
        return (f"<img src='{stem.name}.png' width='900'><p>{prov['samples']:,} samples, {prov['forward_samples']:,} "
                f"forward targets on {prov['pixels_with_labels']:,} distinct pixels; corpus fingerprint "
                f"{prov['fingerprint']}, episodes file sha256 {prov['episodes_sha256'][:12]}.</p>")
    return figure


def vikeymem_figure(out: Path, scale: str):
    def figure(corpus: Path, r: dict) -> str:
        stem = out / f"vikeymem_{r['dataset']}_{scale}"
        prov = figures.vikeymem_rows(corpus, Path(r["data_out"]) / "scenes", stem)
        steps = ", ".join(f"{e['steps']} steps / {len(e['keyframes'])} keyframes" for e in prov["episodes"])
        return f"<img src='{stem.name}.png' width='900'><p>{steps}.</p>"
    return figure


def heatmaps_section(m: dict, ctx: Context) -> str:
    return corpus_section(m, ctx.runs, m["scale"], heatmap_figure(ctx.out, m["scale"]))


def vikeymem_section(m: dict, ctx: Context) -> str:
    return corpus_section(m, ctx.runs, m["scale"], vikeymem_figure(ctx.out, m["scale"]))


def qualitative_section(m: dict, ctx: Context) -> str:
    parts, scale = [], m["scale"]
    for r in m["rows"]:
        found = sorted((Path(r["eval_out"]) / "qualitative").glob("*.png"))
        for png in found:
            dest = ctx.out / f"qualitative_{r['dataset']}_{scale}_{png.stem}.png"
            for twin in (png, png.with_suffix(".pdf")):
                if twin.exists():
                    shutil.copyfile(twin, dest.with_suffix(twin.suffix))
            parts.append(f"<img src='{dest.name}' width='900'><p><a href='{dest.stem}.pdf'>pdf</a></p>")
        if not found:
            parts.append(f"<p>{html.escape(r['dataset'])}: no qualitative figures yet (evaluation incomplete).</p>")
    return "".join(parts) + _provenance(m["rows"], scale, ctx.runs)


PIPELINE_CHECK = ("<p class='check'><b>Pipeline check, not a finding.</b> scale={scale} trains for minutes and cuts "
                  "episodes short: it shows that every stage runs end to end, not how well anything navigates. "
                  "Read numbers from scale=cpu or scale=paper.</p>")

# an experiment's ``report:`` names its renderer: (manifest, context) -> HTML section
RENDERERS = {"table": table_section, "training_efficiency": training_efficiency_section,
             "gt_pixel_heatmaps": heatmaps_section, "qualitative": qualitative_section,
             "vikeymem_visualisation": vikeymem_section}


def claims_section(found: list[dict], ctx: Context) -> str:
    """The Claims section (:mod:`analysis.claims`) of every scale that is not a pipeline check."""
    by_scale: dict[str, dict] = {}
    for m in found:
        by_scale.setdefault(m["scale"], {})[(m["experiment"], m["scale"])] = m
    parts = []
    for scale, manifests in sorted(by_scale.items()):
        if any(m.get("pipeline_check") for m in manifests.values()):
            parts.append(f"<p>scale <b>{html.escape(scale)}</b>: a pipeline check; no verdicts.</p>")
            continue
        lines = claims.verdicts(manifests, scale, load=ctx.load)
        atomic_write(ctx.out / f"claims_{scale}.csv", lambda p: lines.to_csv(p, index=False))
        body = "".join(
            f"<tr><td>{html.escape(r.claim)}</td><td>{html.escape(r.dataset)} {html.escape(r.model)}</td>"
            f"<td>{html.escape(r.a)} vs {html.escape(r.b)}</td><td>{html.escape(r.metric)}</td>"
            f"<td>{_num(r.a_mean)} / {_num(r.b_mean)}</td><td>{_num(r.diff)}</td><td>{_num(r.p, 3)}</td>"
            f"<td><b>{html.escape(r.verdict)}</b> (n={int(r.n)}{_seeds(r.seeds)})</td></tr>" for r in lines.itertuples())
        parts.append(f"<h3>scale {html.escape(scale)}</h3><table class='t'><tr><th>claim of the paper</th><th>rows of</th>"
                     f"<th>a vs b</th><th>metric</th><th>a / b</th><th>a - b</th><th>paired p</th><th>verdict</th></tr>"
                     f"{body}</table><p><a href='claims_{scale}.csv'>csv</a>. Verdicts are computed from the records "
                     f"(paired sign-flip test on the shared val_unseen episodes, p &lt; 0.05); nothing is tuned to them."
                     f"{ONE_SEED if (lines.seeds == 1).any() else ''}</p>")
    return "".join(parts) or "<p>No stored runs yet.</p>"


ONE_SEED = (" A verdict on rows of one training seed compares two trained models, not two recipes: the test "
            f"covers the episodes, not training {tables.SEED_VARIANCE}.")


def _seeds(n: int) -> str:
    return f", {int(n)} seed{'s' if n != 1 else ''}" if n else ""


def _num(x: float, digits: int = 3) -> str:
    return "-" if pd.isna(x) else f"{x:.{digits}f}"


def _render(m: dict, ctx: Context) -> tuple[str, str | None, dict]:
    """One experiment's section: its HTML, the reason its table was refused (or ``None``) and
    the records it loaded (for the Claims)."""
    exp, scale, refused = m["exp"], m["scale"], None
    if exp.report not in RENDERERS:
        raise ValueError(f"experiment {exp.name}: unknown report {exp.report!r}; choose one of {sorted(RENDERERS)}")
    try:
        body = RENDERERS[exp.report](m, ctx)
    except tables.IncomparableRows as e:
        refused = str(e)
        body = f"<p><b>Not tabulated:</b> {html.escape(refused)}</p>"
    if m.get("pipeline_check"):
        body = PIPELINE_CHECK.format(scale=html.escape(scale)) + body
    return f"<h2 id='{exp.name}-{scale}'>{html.escape(exp.artefact)} ({html.escape(scale)})</h2>{body}", refused, ctx.loaded


def artefacts(runs: Path, out: Path, mixed: bool = False, best_of_seeds: bool = False,
              jobs: int = 1) -> tuple[list[str], list[str]]:
    """Every artefact the stored manifests support, as HTML sections (in the paper's order),
    then the Claims section, and the tables refused (rows evaluated differently: see ``--mixed``).
    ``jobs`` > 1 renders the experiments' sections in that many forked processes (each writes
    only its own files: figure and video names carry the experiment's name)."""
    ctx = Context(runs, out, tables.paper_numbers(), mixed, best_of_seeds)
    found = [read_manifest(p) for p in sorted((runs / "experiments").glob("*.json"))]
    ordered = sorted(found, key=lambda m: (m["exp"].order, m["experiment"], m["scale"]))
    parallel = jobs > 1 and len(ordered) > 1
    pool = ProcessPoolExecutor(min(jobs, len(ordered)), mp_context=get_context("fork")) if parallel else nullcontext()
    with pool:
        results = []
        for m, result in zip(ordered, (pool.map if parallel else map)(_render, ordered, [ctx] * len(ordered))):
            results.append(result)
            print(f"wrote {m['exp'].name} ({m['scale']})")
    for _, _, loaded in results:
        ctx.loaded.update(loaded)
    sections = [section for section, _, _ in results]
    refused = [why for _, why, _ in results if why is not None]
    if found:
        sections.append(f"<h2 id='claims'>Claims</h2>{claims_section(found, ctx)}")
    return sections, refused


def bench_section(out: Path) -> str:
    bench_file = out / "bench.json"
    if not bench_file.exists():
        return "<p>No benchmark figures yet: run <code>make bench</code>.</p>"
    bench = json.loads(bench_file.read_text())
    stamp = datetime.fromtimestamp(bench_file.stat().st_mtime, timezone.utc).isoformat(timespec="seconds")
    rows = "".join(f"<tr><td>{html.escape(k)}</td><td>{v:.6g}</td></tr>" for k, v in sorted(bench.items()))
    return f"<p>From <code>make bench</code>, written {stamp}.</p><table>{rows}</table>"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--runs", type=Path, default=ROOT / "runs")
    ap.add_argument("--out", type=Path, default=REPORTS)
    ap.add_argument("--mixed", action="store_true", help="tabulate rows evaluated differently (marked ‡) instead of "
                                                           "refusing the table")
    ap.add_argument("--jobs", type=int, default=min(os.cpu_count() or 1, 4),
                    help="experiments rendered at once, in forked processes (default: the cores, at most 4)")
    ap.add_argument("--best-of-seeds", action="store_true", help="each row's best seed on val_seen (its tuned "
                                                                   "evaluation's score there) instead of the mean over "
                                                                   "seeds (the rows say so)")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    runs, out = args.runs.resolve(), args.out
    out.mkdir(parents=True, exist_ok=True)
    sections, refused = artefacts(runs, out, args.mixed, args.best_of_seeds, args.jobs)
    sections = sections or ["<p>No stored runs yet: run <code>make ablations</code>.</p>"]
    page = f"""<!doctype html><meta charset="utf-8"><title>g2p reports</title>
<style>body{{font-family:sans-serif;max-width:72em;margin:2em auto}}td,th{{padding:2px 10px}}
table.t{{border-collapse:collapse}}table.t td,table.t th{{border-bottom:1px solid #ddd}}.note{{font-size:80%}}</style>
<h1>g2p reports</h1>
<p>Generated {datetime.now(timezone.utc).isoformat(timespec="seconds")} by commit <code>{git_commit()}</code> from
<code>{html.escape(str(runs))}</code>. Each artefact names the runs, scale and commits behind its numbers.</p>
{''.join(sections)}
<h2>Benchmarks</h2>
{bench_section(out)}
"""
    atomic_write(out / "index.html", lambda p: p.write_text(page))
    print(f"wrote {out / 'index.html'} in {time.perf_counter() - t0:.1f} s")
    for why in refused:
        print(f"refused: {why}", file=sys.stderr)
    return 1 if refused else 0


if __name__ == "__main__":
    raise SystemExit(main())
