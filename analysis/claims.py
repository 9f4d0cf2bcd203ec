"""The Claims section: each qualitative claim of the paper against our rows (issue 14).

``analysis/claims.yaml`` lists the claims as data: an experiment, two of its rows (``a``
claimed better than ``b``, or comparable), a metric and the relation. :func:`verdicts` pairs
the two rows' episode records on the episodes both evaluated (same dataset, model and seed),
takes the mean difference ``a - b`` and the paired sign-flip test
(:func:`g2p.metrics.paired_p_value`), and says

* **reproduced**: the difference goes the claimed way and ``p < 0.05`` (``equal``: no
  significant difference);
* **contradicted**: it goes the other way with ``p < 0.05`` (``equal``: a significant one);
* **inconclusive at this power**: otherwise;
* **not run**: a row is missing or incomplete.

Each line also says how many training seeds the two rows share (``seeds``). With one, the test
covers the episodes only: it says these two trained models differ, not that their recipes do (two
seeds of one cpu recipe differed by 7 points of SR at p 0.0005, ``docs/cpu_instrument.md`` section
29), and the report says so under the section.

``train.images_per_sample`` is one number per training run: compared, not tested. The
verdicts are results: nothing is tuned to them, and a smoke run (``scale.pipeline_check``)
gets no verdicts at all.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import yaml

from analysis import tables
from g2p.metrics import paired_p_value

CLAIMS = Path(__file__).resolve().parent / "claims.yaml"
RELATIONS = ("greater", "less", "equal")


@dataclass(frozen=True)
class Claim:
    experiment: str
    a: str
    b: str
    metric: str
    relation: str
    paper: str

    def __post_init__(self) -> None:
        if self.relation not in RELATIONS:
            raise ValueError(f"claim {self.paper!r}: relation {self.relation!r} is not one of {', '.join(RELATIONS)}")


def load_claims(path: Path = CLAIMS) -> list[Claim]:
    return [Claim(**c) for c in yaml.safe_load(path.read_text())]


def verdict(diff: float, p: float | None, relation: str) -> str:
    if p is None:
        if relation == "equal":
            return "compared (one number per run: no test)"
        return "as claimed (one number per run: no test)" if _claimed_way(diff, relation) else \
            "not as claimed (one number per run: no test)"
    if relation == "equal":
        return "contradicted" if p < tables.SIGNIFICANT else "reproduced"
    if p >= tables.SIGNIFICANT or diff == 0:
        return "inconclusive at this power"
    return "reproduced" if _claimed_way(diff, relation) else "contradicted"


def _claimed_way(diff: float, relation: str) -> bool:
    return diff > 0 if relation == "greater" else diff < 0


def verdicts(manifests: dict[tuple[str, str], dict], scale: str, claims: list[Claim] | None = None,
             load=tables.load) -> pd.DataFrame:
    """One line per claim and benchmark (and model): the rows' means, the difference, p and
    the verdict. ``manifests``: ``(experiment, scale) -> manifest`` (:func:`g2p.experiment.read_manifest`);
    ``load`` reads a manifest's records (the report passes its own cache: its tables read them already)."""
    lines, read = [], {}
    for c in claims if claims is not None else load_claims():
        m = manifests.get((c.experiment, scale))
        if m is None:
            lines.append(_line(c, "-", "-", verdict="not run", n=0))
            continue
        if c.experiment not in read:  # several claims per experiment: its records read once
            read[c.experiment] = load(m)
        episodes, rows = read[c.experiment]
        keys = sorted({(r["dataset"], r["model"]) for r in rows.to_dict("records")}) if len(rows) else []
        for dataset, model in keys:
            lines.append(_compare(c, episodes, rows, dataset, model))
        if not keys:
            lines.append(_line(c, "-", "-", verdict="not run", n=0))
    return pd.DataFrame(lines)


def _compare(c: Claim, episodes: pd.DataFrame, rows: pd.DataFrame, dataset: str, model: str) -> dict:
    mine = rows[(rows.dataset == dataset) & (rows.model == model)]
    have = {r: mine[mine.row == r] for r in (c.a, c.b)}
    if any(len(f) == 0 or not f.complete.all() for f in have.values()):
        return _line(c, dataset, model, verdict="not run", n=0)
    seeds = len(set(have[c.a].seed) & set(have[c.b].seed))
    if c.metric.startswith("train."):
        field = c.metric.split(".", 1)[1]
        va, vb = (float(have[r][field].mean()) if field in have[r] else np.nan for r in (c.a, c.b))
        if np.isnan(va) or np.isnan(vb):
            return _line(c, dataset, model, verdict="not run", n=0)
        return _line(c, dataset, model, a_mean=va, b_mean=vb, diff=va - vb, p=None,
                     verdict=verdict(va - vb, None, c.relation), n=1, seeds=seeds)
    ep = episodes[(episodes.dataset == dataset) & (episodes.model == model)]
    per = {r: ep[ep.row == r].groupby("episode_id")[c.metric].mean() for r in (c.a, c.b)}
    shared = per[c.a].index.intersection(per[c.b].index)
    a, b = per[c.a].loc[shared].to_numpy(float), per[c.b].loc[shared].to_numpy(float)
    if not len(shared):
        return _line(c, dataset, model, verdict="not run", n=0)
    p = paired_p_value(a, b)
    return _line(c, dataset, model, a_mean=float(a.mean()), b_mean=float(b.mean()), diff=float((a - b).mean()), p=p,
                 verdict=verdict(float((a - b).mean()), p, c.relation), n=len(shared), seeds=seeds)


def _line(c: Claim, dataset: str, model: str, **kw) -> dict:
    return {"claim": c.paper, "experiment": c.experiment, "a": c.a, "b": c.b, "metric": c.metric,
            "relation": c.relation, "dataset": dataset, "model": model, "a_mean": np.nan, "b_mean": np.nan,
            "diff": np.nan, "p": np.nan, "seeds": 0, **kw}
