"""Experiments and their manifests: what a paper artefact runs and how its table reads.

An experiment is one ``experiments/{name}.yaml``: the rows it runs (each a label and the
overrides of the full model that make it), the overrides every evaluation of it takes, the
language subset of multilingual data it is scored on, the renderer that turns its runs into
the artefact (``report``) and, for a table, the table itself (title, columns, reference row)::

    artefact: "Table 3b: losses and semantic embeddings"
    report: table
    table:
      name: table3b                     # its rows in analysis/paper_numbers.csv, the file stem
      title: Losses and visual semantic embeddings
      source: Table 3b (tab:ablation_component)
      first_column: Model Configuration
      columns: [r2r.success, r2r.spl, rxr.success, rxr.spl]   # benchmark.metric (g2p.metrics.METRICS)
      reference: full                   # rows are tested against it
    rows:
      full: {label: Full Model}
      no_angular: {label: "w/o Angular Loss", overrides: [loss=no_angular]}
    eval: [policy=vlm]

A new row is one entry in the file. :mod:`g2p.sweep` plans an experiment's stages and writes
its *manifest* (``{runs}/experiments/{name}-{scale}.json``: the experiment itself, and per
row the stage folders behind it), which is all :mod:`analysis` reads.
"""
from __future__ import annotations

import json
import os
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

import yaml

from g2p.metrics import METRICS
from g2p.store import atomic_write

OUTS = ("data_out", "train_out", "eval_out")  # a manifest row's stage folders (relative to runs/ on disk; None: none)


@dataclass(frozen=True)
class Row:
    label: str
    overrides: tuple[str, ...] = ()


@dataclass(frozen=True)
class Column:
    dataset: str  # benchmark: r2r | rxr
    metric: str  # a g2p.metrics.METRICS name

    @property
    def label(self) -> str:
        return METRICS[self.metric].label

    @property
    def better(self) -> str:
        return METRICS[self.metric].better


@dataclass(frozen=True)
class TableSpec:
    name: str
    title: str
    source: str  # the paper's table it reproduces
    columns: tuple[Column, ...]
    first_column: str = "Model Configuration"
    reference: str | None = None  # the full model's row: significance is tested against it

    @classmethod
    def parse(cls, body: dict, where: str) -> "TableSpec":
        body = dict(body)
        known = {f.name for f in fields(cls)}
        if unknown := sorted(set(body) - known):
            raise ValueError(f"{where}: unknown table key(s) {unknown}; a table has {sorted(known)}")
        columns = []
        for c in body.pop("columns", None) or ():
            if isinstance(c, dict):  # a manifest's stored form
                c = f"{c['dataset']}.{c['metric']}"
            dataset, _, metric = str(c).partition(".")
            if metric not in METRICS:
                raise ValueError(f"{where}: table column {c!r} is not benchmark.metric with a metric of "
                                 f"{sorted(METRICS)}")
            columns.append(Column(dataset, metric))
        if not columns:
            raise ValueError(f"{where}: a table needs columns, e.g. [r2r.success, r2r.spl]")
        try:
            return cls(columns=tuple(columns), **body)
        except TypeError as e:
            raise ValueError(f"{where}: {e}") from None


@dataclass(frozen=True)
class Experiment:
    """One paper artefact (``experiments/{name}.yaml``)."""

    name: str
    artefact: str
    report: str  # the analysis renderer (analysis.RENDERERS) that turns its runs into the artefact
    rows: dict[str, Row] = field(default_factory=dict)  # in the paper's order
    eval: tuple[str, ...] = ()  # overrides every evaluation of this experiment takes
    languages: tuple[str, ...] | None = None  # evaluated on this language subset of multilingual (RxR) data
    per_model: bool = False  # rows crossed with the scale's models (Table 1, training efficiency)
    default: bool = True  # run by experiments=[all] (false: only when named, e.g. rows that need an endpoint)
    table: TableSpec | None = None
    order: int = 0  # its place in the report (the paper's order)

    @classmethod
    def parse(cls, name: str, body: dict, where: str) -> "Experiment":
        body = dict(body or {})
        known = {f.name for f in fields(cls)} - {"name"}
        if unknown := sorted(set(body) - known):
            raise ValueError(f"{where}: unknown key(s) {unknown}; an experiment has {sorted(known)}")
        rows = {}
        for row, spec in (body.pop("rows", None) or {}).items():
            spec = {"overrides": spec} if isinstance(spec, list) else dict(spec or {})
            if not isinstance(spec.get("overrides", []), list) or set(spec) - {"label", "overrides"}:
                raise ValueError(f"{where}: row {row!r} must be {{label: ..., overrides: [...]}}, got {spec}")
            rows[str(row)] = Row(str(spec.get("label", row)), tuple(spec.get("overrides", ())))
        table = body.pop("table", None)
        for k in ("eval", "languages"):
            if body.get(k) is not None:
                body[k] = tuple(body[k])
        try:
            return cls(name=name, rows=rows, table=TableSpec.parse(table, where) if table else None, **body)
        except TypeError as e:
            raise ValueError(f"{where}: {e}") from None


def load_experiment(path: Path, order: int = 0) -> Experiment:
    return Experiment.parse(path.stem, {**(yaml.safe_load(path.read_text()) or {}), "order": order}, str(path))


def load_catalogue(folder: Path, order: tuple[str, ...] = ()) -> tuple[Experiment, ...]:
    """Every ``{folder}/*.yaml``: those named in ``order`` first, in that order, then the rest by name."""
    paths = sorted(Path(folder).glob("*.yaml"), key=lambda p: (order.index(p.stem) if p.stem in order else len(order),
                                                              p.stem))
    return tuple(load_experiment(p, i) for i, p in enumerate(paths))


# --- manifests ------------------------------------------------------------------------------------
def manifest(exp: Experiment, scale: str, overrides: list[str], datasets: list[str], seeds: list[int],
             rows: list[dict], pipeline_check: bool = False) -> dict:
    """What analysis reads of one experiment at one scale: the experiment and its row stages
    (``pipeline_check``: the scale only checks the pipeline; its numbers are no findings)."""
    return {"experiment": exp.name, "scale": scale, "overrides": list(overrides), "datasets": list(datasets),
            "seeds": list(seeds), "pipeline_check": pipeline_check, "spec": asdict(exp), "rows": rows}


def write_manifests(manifests: dict[str, dict], runs: str | Path) -> list[Path]:
    """``{runs}/experiments/{name}-{scale}.json`` each, the folders relative to ``runs`` so the
    manifest moves with it."""
    paths = []
    for name, m in manifests.items():
        rows = [{k: os.path.relpath(v, runs) if k in OUTS and v else v for k, v in r.items()} for r in m["rows"]]
        path = Path(runs) / "experiments" / f"{name}-{m['scale']}.json"
        atomic_write(path, lambda f, m={**m, "rows": rows}: f.write_text(json.dumps(m, indent=1)))
        paths.append(path)
    return paths


def read_manifest(path: str | Path) -> dict:
    """A manifest with its stage folders made absolute and its experiment parsed (``exp``)."""
    path = Path(path)
    runs = path.resolve().parent.parent
    m = json.loads(path.read_text())
    if "spec" not in m:
        raise ValueError(f"{path} was written by an older g2p (no experiment spec in it); rerun python -m experiments "
                         f"with the same settings (complete stages are skipped) to rewrite it")
    m["rows"] = [{k: str(runs / v) if k in OUTS and v and not Path(v).is_absolute() else v for k, v in r.items()}
                 for r in m["rows"]]
    spec = dict(m["spec"])
    spec["rows"] = {k: {"label": r["label"], "overrides": list(r["overrides"])} for k, r in spec["rows"].items()}
    m["exp"] = Experiment.parse(spec.pop("name"), spec, str(path))
    return m
