"""The paper's tables from run records: Table 1, Table 2, Table 3a, Table 3b and the horizon
table (App. C), each as Markdown, LaTeX (booktabs; best bold, second underlined, as the
paper marks them) and HTML, with the published numbers (``paper_numbers.csv``) above ours.

Records are plain data (lm-evaluation-harness style): :func:`load` turns an experiment's
manifest (written by the sweep) into one frame of episode records and one of row facts;
:func:`build` computes every cell from them (means, 95% bootstrap intervals, a paired
sign-flip test against the full model); the renderers only format cells.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

import pyarrow.parquet as pq

from g2p.experiment import Column, Experiment, TableSpec
from g2p.metrics import METRICS, bootstrap_ci, bootstrap_ci_grouped, paired_p_value
from g2p.provenance import comparability, describe_difference
from g2p.records import UNASKED, policy_s_per_call, record_files

PAPER_NUMBERS = Path(__file__).resolve().parent / "paper_numbers.csv"
BENCHMARK = {"embedded_r2r": "r2r", "r2r_ce": "r2r", "embedded_rxr": "rxr", "rxr_ce": "rxr"}
BLOCK = {"r2r": "R2R-CE Val-Unseen", "rxr": "RxR-CE Val-Unseen"}
NAME = {"r2r": "R2R", "rxr": "RxR"}
SIGNIFICANT = 0.05
CHECKS = "Parse failures / fallbacks / unreachable"


# --- records ---------------------------------------------------------------------------------------
def paper_numbers(path: Path = PAPER_NUMBERS) -> pd.DataFrame:
    return pd.read_csv(path, comment="#", keep_default_na=False, na_values=[""])


def load(manifest: dict) -> tuple[pd.DataFrame, pd.DataFrame]:
    """(episodes, rows) of one experiment at one scale from its manifest
    (:func:`g2p.experiment.read_manifest`): every complete evaluation's episode records (the
    metrics of :data:`g2p.metrics.METRICS` it holds), and per row its state, counts, timing
    and provenance. An evaluation the manifest lists under several seeds (a reference policy's row,
    which trains nothing and which no seed changes: one stage) is read once, under its first seed:
    listed again, its episodes would count as independent seeds and narrow its interval."""
    episodes, rows, read = [], [], set()
    for r in manifest["rows"]:
        if r["row"] is None or (r["row"], r["eval_out"]) in read:  # an eval folder is one dataset's
            continue
        read.add((r["row"], r["eval_out"]))
        out, facts = Path(r["eval_out"]), {"row": r["row"], "dataset": BENCHMARK.get(r["dataset"], r["dataset"]),
                                           "model": r["model"], "seed": r.get("seed", 0), "eval_out": r["eval_out"],
                                           "train_out": r["train_out"]}
        summary = json.loads((out / "summary.json").read_text()) if (out / "summary.json").exists() else None
        recorded = summary["episodes"] if summary else len(record_files(out))
        facts.update(complete=bool(summary and summary["complete"]), episodes=recorded,
                     expected=summary["expected"] if summary else None, commits=_commits(out, *([Path(r["train_out"])] if r["train_out"] else [])))
        prov = json.loads((out / "provenance.json").read_text()) if (out / "provenance.json").exists() else {}
        facts["comparable"] = json.dumps(comparability(prov), sort_keys=True) if prov else None
        facts["decoding"] = _decoding(out)
        facts["chosen_by"] = _chosen_by(prov.get("tuning"))
        if facts["complete"]:
            stored = set(pq.read_schema(out / "records.parquet").names)
            columns = ["episode_id", *(m for m in METRICS if m in stored), *(c for c in UNASKED if c in stored)]
            table = pd.read_parquet(out / "records.parquet", columns=columns)
            episodes.append(table.assign(row=r["row"], dataset=facts["dataset"], model=r["model"], seed=facts["seed"]))
            facts.update(policy_s=policy_s_per_call(table),
                         parse_failure_rate=summary.get("parse_failure_rate", 0.0),
                         fallbacks=sum(summary.get("fallbacks", {}).values()), unreachable=summary.get("unreachable", 0),
                         dtw=",".join(summary.get("dtw", ["exact"])), languages=",".join(prov.get("languages") or []))
        if r["train_out"] and (record := Path(r["train_out"]) / "train_record.json").exists():
            rec = json.loads(record.read_text())
            facts.update(device_hours=rec["device_hours"], images_per_sample=rec.get("images_per_sample"))
        rows.append(facts)
    return (pd.concat(episodes, ignore_index=True) if episodes else pd.DataFrame()), pd.DataFrame(rows)


def _commits(*outs: Path) -> list[str]:
    found = set()
    for out in outs:
        for job in (out / "jobs").glob("*.json") if (out / "jobs").exists() else ():
            found.add(json.loads(job.read_text()).get("commit", "unknown"))
    return sorted(found)


# --- cells -----------------------------------------------------------------------------------------
@dataclass
class Cell:
    value: float | None = None
    ci: tuple[float, float] | None = None
    significant: bool = False  # differs from the reference row (paired test, p < 0.05)
    note: str = ""  # shown instead of a value: "not run", "incomplete 3/8"
    rank: int = 0  # 1 best, 2 second (within its block of rows)


@dataclass
class Line:
    label: str
    cells: list[Cell]
    checks: str = ""  # ours: parse-failure rate, fallbacks and unreachable goals per benchmark


@dataclass
class Table:
    spec: TableSpec
    blocks: list[tuple[str, list[Line]]]  # (block title, lines)
    provenance: list[dict] = field(default_factory=list)
    reference: str = "the full model"  # the label of the row significance is tested against
    seeds: frozenset[int] = frozenset()  # how many training seeds our trained rows pool (the note says what that covers)


class IncomparableRows(ValueError):
    """Rows of one benchmark evaluated on different episodes or simulator settings."""


def _decoding(out: Path) -> str:
    """How a learned policy's answers were decoded, where it is not the default greedy rule
    (``policy.params.decode``, :func:`g2p.model.decode.region_first`), and which setting was chosen
    on which split (a tuned evaluation's provenance, :mod:`g2p.tune`): the label says so."""
    claim, prov = out / "eval.json", out / "provenance.json"
    params = json.loads(claim.read_text())["config"]["policy"].get("params") or {} if claim.exists() else {}
    facts = json.loads(prov.read_text()) if prov.exists() else {}
    tuning, calibration = facts.get("tuning"), facts.get("calibration")
    chosen = (f"; {tuning['key'].rsplit('.', 1)[-1]} chosen on {tuning['split']} among "
              f"{', '.join(str(c['value']) for c in tuning['candidates'])}") if tuning else ""
    if params.get("decode", "greedy") == "greedy":
        return chosen.lstrip("; ")
    stop = params.get("stop_threshold")
    stop = f"{stop:.4g}" if isinstance(stop, float) else stop
    share = f" (stops at {calibration['stop_share']} of held-out non-STOP states, g2p.calibrate)" if calibration else ""
    return (f"{params['decode']} decoding: STOP at p >= {stop}{share}, turns at "
            f"{params.get('turn_threshold')}{' pooled' if params.get('turns') == 'pooled' else ''}, "
            f"{params.get('digits', 'argmax')} digits{chosen}")


def _chosen_by(tuning: dict | None) -> float | None:
    """What a best-of-seeds table may choose a seed by: the score this evaluation's own setting had
    on its tuning split (:func:`g2p.tune.choose`'s record; val_seen, never the reported split), or
    None for an evaluation that ran on no other split."""
    if not tuning:
        return None
    return next(c["score"] for c in tuning["candidates"] if c["value"] == tuning["chosen"])


def _mismatched(spec: TableSpec, rows: pd.DataFrame, allow_mixed: bool) -> dict[tuple[str, str], str]:
    """(row, model) -> what differs, for rows whose provenance does not match the reference
    row's on the same benchmark; raises unless ``allow_mixed``."""
    out: dict[tuple[str, str], str] = {}
    known = rows[rows.comparable.notna()] if len(rows) else rows
    for dataset, group in known.groupby("dataset") if len(known) else ():
        if group.comparable.nunique() < 2:
            continue
        ref = group[group.row == spec.reference]
        base = (ref if len(ref) else group).comparable.mode().iloc[0]
        for _, r in group[group.comparable != base].iterrows():
            why = describe_difference(json.loads(base), json.loads(r.comparable))
            if not allow_mixed:
                raise IncomparableRows(f"{spec.name}: row {r.row!r} [{r.model}] on {NAME.get(dataset, dataset)} was "
                                       f"evaluated differently from the others ({why}); rerun it alike, or tabulate "
                                       f"the rows side by side, marked, with --mixed")
            seen = out.get((r.row, r.model))
            out[(r.row, r.model)] = (f"{seen}; " if seen else "") + f"{NAME.get(dataset, dataset)}: {why}"
    return out


def build(exp: Experiment, episodes: pd.DataFrame, rows: pd.DataFrame, paper: pd.DataFrame, scale: str,
          resamples: int = 1000, allow_mixed: bool = False, best_of_seeds: bool = False) -> Table:
    """The table's cells. Rows of one benchmark must share their provenance's comparability
    fields (dataset version, episode ids, split, simulator settings; :mod:`g2p.provenance`):
    otherwise :class:`IncomparableRows`, or with ``allow_mixed`` the odd rows marked ``‡``.
    Several seeds: mean ± 95% CI across seeds and episodes; ``best_of_seeds`` shows each row's
    best seed on val_seen instead (:func:`best_seed`) and says so in its label, and a row whose seeds
    have no val_seen score keeps the mean over them, its label saying why."""
    spec = exp.table
    pub = paper[paper.table == spec.name]
    published = []
    for row in dict.fromkeys(pub.row):  # the paper's rows, in its order
        sel = pub[pub.row == row]
        values = {(d, m): v for d, m, v in zip(sel.dataset, sel.metric, sel.value)}
        size = sel["size"].iloc[0]
        label = f"{sel.label.iloc[0]} ({size})" if isinstance(size, str) and size not in ("", "-") else sel.label.iloc[0]
        published.append(Line(label, [Cell(values.get((c.dataset, c.metric))) for c in spec.columns]))
    ours = []
    models = list(dict.fromkeys(rows.model)) if len(rows) else []
    odd = _mismatched(spec, rows, allow_mixed)
    chosen: dict[tuple[str, str], bool] = {}  # (row, model) -> best_seed picks one seed on every benchmark
    for model, row, label in _lines(exp, rows, models):
        cells = [_cell(spec, c, row, model, episodes, rows, resamples, best_of_seeds) for c in spec.columns]
        mine = rows[(rows.row == row) & (rows.model == model)]
        decoding = _decodings(mine)
        mark = decoding + (f" ‡ ({odd[(row, model)]})" if (row, model) in odd else "")
        n = mine.seed.nunique()
        chosen[(row, model)] = best_of_seeds and _chooses(rows, row, model)
        seeds = "" if n < 2 else f", best of {n} seeds on val_seen" if chosen[(row, model)] else f", {n} seeds" + \
            (" (none chosen: no val_seen score, tune.*)" if best_of_seeds else "")
        ours.append(Line(f"{label} [{model}{seeds}]{mark}", cells, _checks(rows, row, model)))
    blocks = [("published in the paper", published)] if published else []
    if ours:
        blocks.append((f"ours (scale={scale})", ours))
    for _, lines in blocks:
        _rank(spec.columns, lines)
    prov = rows.to_dict("records") if len(rows) else []
    ref = exp.rows.get(spec.reference)
    trained = rows[rows.train_out.fillna("").astype(bool)] if len(rows) else rows  # pandas 3: a missing str is NaN
    seeds = frozenset(1 if chosen.get((row, model)) else n
                      for (row, model), n in trained.groupby(["row", "model"]).seed.nunique().items())
    return Table(spec, blocks, prov, ref.label if ref else "the full model", seeds)


def _decodings(mine: pd.DataFrame) -> str:
    """A row's decoding rule for its label: once, or, where its models' rules differ (a threshold set per
    model, ``stop_share``), once per seed (and benchmark, where the row ran on several)."""
    several = mine.dataset.nunique() > 1
    rules = sorted({(f"{b} " if several else "") + f"seed {int(s)}": d
                    for b, s, d in zip(mine.dataset, mine.seed, mine.decoding) if d}.items())
    if len({d for _, d in rules}) <= 1:
        return f" ({rules[0][1]})" if rules else ""
    return " (" + "; ".join(f"{model}: {d}" for model, d in rules) + ")"


def _lines(exp: Experiment, rows: pd.DataFrame, models: list[str]) -> list[tuple[str, str, str]]:
    """(model, row, label) of our table's lines, model by model in the manifest's order: each row under the
    models the manifest evaluates it with (a reference policy's row, which trains nothing, is shown under its
    policy's name only, not crossed with every trained model), and a row the manifest lacks once, under the
    first model, as "not run"."""
    present = set(zip(rows.row, rows.model)) if len(rows) else set()
    planned = {row for row, _ in present}
    return [(model, row, entry.label) for model in models for row, entry in exp.rows.items()
            if (row, model) in present or (row not in planned and model == models[0])]


def _reference_model(rows: pd.DataFrame, reference: str, model: str) -> str:
    """The model whose reference row a row of ``model`` is tested against: its own, or, for a row whose
    model has no reference row (a reference policy's, named after the policy), the first model that has."""
    theirs = list(dict.fromkeys(rows[rows.row == reference].model)) if len(rows) else []
    return model if model in theirs or not theirs else theirs[0]


def _select(frame: pd.DataFrame, row: str, model: str, dataset: str, seeds: list | None = None) -> pd.DataFrame:
    sel = frame[(frame.row == row) & (frame.model == model) & (frame.dataset == dataset)] if len(frame) else frame
    return sel[sel.seed.isin(seeds)] if seeds is not None and len(sel) else sel


def best_seed(rows: pd.DataFrame, row: str, model: str, dataset: str) -> list | None:
    """``[seed]`` of the seed whose evaluation scored best on its tuning split (``chosen_by``: val_seen,
    :func:`_chosen_by`; ties: the lowest seed), for a best-of-n row, which is then flagged; None
    (every seed) when a seed has no such score: choosing by the reported split's SR would be tuning on
    it. A row gets the score from a tuned evaluation (``tune.*``; one value, ``tune.values=[v]``, is
    only a val_seen run of the setting)."""
    mine = _select(rows, row, model, dataset)
    if not len(mine) or mine.chosen_by.isna().any():
        return None
    return [int(mine[mine.chosen_by == mine.chosen_by.max()].seed.min())]


def _chooses(rows: pd.DataFrame, row: str, model: str) -> bool:
    """Whether :func:`best_seed` chooses a seed of the row on every benchmark it ran on."""
    mine = rows[(rows.row == row) & (rows.model == model)]
    return len(mine) > 0 and all(best_seed(rows, row, model, d) is not None for d in set(mine.dataset))


def _cell(spec: TableSpec, c: Column, row: str, model: str, episodes: pd.DataFrame, rows: pd.DataFrame,
          resamples: int, best_of_seeds: bool = False) -> Cell:
    """One of our cells: over every seed's episodes (mean; 95% interval resampling seeds, then
    episodes within them), or, with ``best_of_seeds``, the best seed's only."""
    facts = _select(rows, row, model, c.dataset)
    if not len(facts):
        return Cell(note="not run")
    if c.metric == "device_hours":
        hours = facts["device_hours"].dropna() if "device_hours" in facts else []
        return Cell(float(np.mean(hours))) if len(hours) else Cell(note="not trained")
    if not facts.complete.all():
        expected = facts.expected.sum() if facts.expected.notna().all() else "?"
        return Cell(note=f"incomplete {int(facts.episodes.sum())}/{expected}")
    seeds = best_seed(rows, row, model, c.dataset) if best_of_seeds else None
    if c.metric == "policy_s":
        return Cell(float(_select(facts, row, model, c.dataset, seeds).policy_s.mean()))
    mine = _select(episodes, row, model, c.dataset, seeds)
    if c.metric not in mine:
        return Cell(note="not recorded")  # e.g. token counts of a policy that reports none
    groups = [g[c.metric].to_numpy(np.float64) for _, g in mine.groupby("seed")]
    groups = [x[np.isfinite(x)] for x in groups]
    if not any(len(x) for x in groups):
        return Cell(note="no finite value")
    scale = 100.0 if METRICS[c.metric].percent else 1.0
    pooled = np.concatenate(groups)
    lo, hi = bootstrap_ci(pooled, resamples) if len(groups) == 1 else bootstrap_ci_grouped(groups, resamples)
    cell = Cell(scale * float(pooled.mean()), (scale * lo, scale * hi))
    if spec.reference and row != spec.reference and c.metric in ("success", "spl"):
        theirs = _reference_model(rows, spec.reference, model)
        ref = _select(episodes, spec.reference, theirs, c.dataset,
                      best_seed(rows, spec.reference, theirs, c.dataset) if best_of_seeds else None)
        # one seed on a side (a chosen one, the only one, or a reference policy's one evaluation): pairs by
        # episode, that side's episode with each of the other's seeds; else by seed and episode
        on = ["episode_id"] if mine.seed.nunique() == 1 or ref.seed.nunique() == 1 else ["seed", "episode_id"]
        both = mine[[*on, c.metric]].merge(ref[[*on, c.metric]], on=on)
        if len(both):
            cell.significant = paired_p_value(both[f"{c.metric}_x"], both[f"{c.metric}_y"]) < SIGNIFICANT
    return cell


def _checks(rows: pd.DataFrame, row: str, model: str) -> str:
    """What the numbers rest on besides the metrics: parse failures (the fallback each one got
    is counted in the fallbacks), fallbacks, and unreachable goals (excluded from NE)."""
    parts = []
    for _, f in rows[(rows.row == row) & (rows.model == model)].iterrows():
        if f.get("complete") and pd.notna(f.get("parse_failure_rate")):
            scored = [f"nDTW {f.dtw}"] if f.get("dtw") not in (None, "exact") else []  # exact DTW is the default
            subset = [f"{f.languages} subset"] if f.get("languages") else []
            parts.append(", ".join([f"{NAME.get(f.dataset, f.dataset)}: parse {100 * f.parse_failure_rate:.1f}%",
                                    f"fallbacks {int(f.fallbacks)}", f"unreachable {int(f.unreachable)}",
                                    *subset, *scored]))
    return "; ".join(parts)


def _rank(columns: tuple[Column, ...], lines: list[Line]) -> None:
    """Best (1) and second (2) of every column within a block; ties share the rank."""
    for j, c in enumerate(columns):
        values = sorted({round(line.cells[j].value, 6) for line in lines if line.cells[j].value is not None},
                        reverse=c.better == "max")
        if len(values) < 2:
            continue
        for line in lines:
            v = line.cells[j].value
            if v is not None and round(v, 6) in values[:2]:
                line.cells[j].rank = values.index(round(v, 6)) + 1


# --- rendering -------------------------------------------------------------------------------------
def _digits(metric: str) -> int:
    return METRICS[metric].digits


def _text(cell: Cell, metric: str, ci: str = " ± ", dagger: str = "†") -> str:
    if cell.value is None:
        return cell.note or "-"
    d = _digits(metric)
    s = f"{cell.value:.{d}f}"
    if cell.ci is not None:
        s += f"{ci}{(cell.ci[1] - cell.ci[0]) / 2:.{d}f}"
    return s + (dagger if cell.significant else "")


def _header(spec: TableSpec) -> list[str]:
    arrow = {"max": "↑", "min": "↓"}
    return [f"{NAME[c.dataset]} {c.label}{arrow[c.better]}" for c in spec.columns]


# what a row of one training seed leaves out of its interval, and the evidence (the tables' note, the Claims section)
SEED_VARIANCE = ("(two seeds of one cpu recipe differed by 7 points of SR, docs/cpu_instrument.md section 29); "
                 "seeds=[0,1,2] trains several")


def _note(t: Table) -> str:
    pooled = " (a row of several seeds: over its seeds, then their episodes)" if any(n > 1 for n in t.seeds) else ""
    single = f" A trained row of one seed: its interval leaves out the training seed's own variance {SEED_VARIANCE}." \
        if 1 in t.seeds else ""
    return (f"Ours: mean ± half-width of the 95% bootstrap interval over episodes{pooled}; † differs from "
            f"{t.reference} (paired sign-flip test, p < {SIGNIFICANT}). "
            f"SR/OS/SPL/nDTW in %, NE in m, Inf. T in s per VLM call (policy time), Train T in device-hours. "
            f"Best bold, second underlined, within each block. NE excludes unreachable goals (counted in the "
            f"last column); every parse failure got a counted fallback; ‡ marks a row evaluated differently "
            f"(tabulated with --mixed).{single}")


def markdown(t: Table) -> str:
    spec = t.spec
    head = [spec.first_column, *_header(spec), CHECKS]
    out = [f"**{spec.title}** (reproduces {spec.source})", "", "| " + " | ".join(head) + " |",
           "|" + "---|" * len(head)]
    for title, lines in t.blocks:
        out.append(f"| *{title}* |" + " |" * (len(spec.columns) + 1))
        for line in lines:
            cells = []
            for c, cell in zip(spec.columns, line.cells):
                s = _text(cell, c.metric)
                cells.append(f"**{s}**" if cell.rank == 1 else f"<u>{s}</u>" if cell.rank == 2 else s)
            out.append(f"| {line.label} | " + " | ".join(cells) + f" | {line.checks or '-'} |")
    return "\n".join(out + ["", _note(t), ""])


def latex(t: Table) -> str:
    spec = t.spec
    groups = []  # consecutive columns of one dataset share a \multicolumn header
    for c in spec.columns:
        if groups and groups[-1][0] == c.dataset:
            groups[-1][1] += 1
        else:
            groups.append([c.dataset, 1])
    arrow = {"max": r"$\uparrow$", "min": r"$\downarrow$"}
    spans = " & ".join(rf"\multicolumn{{{n}}}{{c}}{{{BLOCK[d]}}}" for d, n in groups)
    rules, start = [], 2
    for _, n in groups:
        rules.append(rf"\cmidrule(lr){{{start}-{start + n - 1}}}")
        start += n
    out = [r"\begin{tabular}{l" + "".join("|" + "c" * n for _, n in groups) + "|l}", r"\toprule",
           rf"\multirow{{2}}{{*}}{{{spec.first_column}}} & {spans} & \multirow{{2}}{{*}}{{{_tex(CHECKS)}}} \\",
           " ".join(rules), " & " + " & ".join(f"{_tex(c.label)}{arrow[c.better]}" for c in spec.columns) + r" & \\"]
    for title, lines in t.blocks:
        out += [r"\midrule", rf"\multicolumn{{{len(spec.columns) + 2}}}{{l}}{{\textit{{{_tex(title)}}}}} \\"]
        for line in lines:
            cells = []
            for c, cell in zip(spec.columns, line.cells):
                s = _tex(_text(cell, c.metric, ci=r"{\scriptsize$\pm$", dagger=""))
                if cell.ci is not None:
                    s += "}"
                s += r"$^\dagger$" if cell.significant else ""
                cells.append(rf"\textbf{{{s}}}" if cell.rank == 1 else rf"\underline{{{s}}}" if cell.rank == 2 else s)
            out.append(f"{_tex(line.label)} & " + " & ".join(cells) + f" & {{\\scriptsize {_tex(line.checks or '-')}}}"
                       + r" \\")
    return "\n".join(out + [r"\bottomrule", r"\end{tabular}", ""])


def _tex(s: str) -> str:
    return (s.replace("_", r"\_").replace("%", r"\%").replace("&", r"\&").replace("#", r"\#")
            .replace("‡", r"$\ddagger$"))


def html(t: Table) -> str:
    import html as h

    spec = t.spec
    head = "".join(f"<th>{h.escape(x)}</th>" for x in [spec.first_column, *_header(spec), CHECKS])
    body = []
    for title, lines in t.blocks:
        body.append(f"<tr><td colspan='{len(spec.columns) + 2}'><i>{h.escape(title)}</i></td></tr>")
        for line in lines:
            cells = []
            for c, cell in zip(spec.columns, line.cells):
                s = h.escape(_text(cell, c.metric))
                cells.append(f"<td><b>{s}</b></td>" if cell.rank == 1 else f"<td><u>{s}</u></td>" if cell.rank == 2
                             else f"<td>{s}</td>")
            body.append(f"<tr><td>{h.escape(line.label)}</td>{''.join(cells)}<td class='note'>"
                        f"{h.escape(line.checks or '-')}</td></tr>")
    return (f"<table class='t'><caption>{h.escape(spec.title)} (reproduces {h.escape(spec.source)})</caption>"
            f"<tr>{head}</tr>{''.join(body)}</table><p class='note'>{h.escape(_note(t))}</p>")
