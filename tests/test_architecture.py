"""The shape of the code: imports only point down, and each extension is one class plus one
file (issue 18). The extension test copies the sources, adds a history strategy, a policy, a
metric and a Table 3b row the way the README says to, counts the files that changed, and runs
the extended copy end to end."""
from __future__ import annotations

import ast
import filecmp
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("g2p", "analysis", "experiments", "benchmarks")
# entry points: what a user or the scheduler runs; nothing below them imports them
ENTRY = {"g2p.train", "g2p.evaluate", "g2p.sweep", "g2p.status", "g2p.rescore", "g2p.serve", "g2p.__main__",
         "g2p.data.__main__"}


def _modules() -> dict[str, Path]:
    found = {}
    for pkg in PACKAGES:
        for path in (ROOT / pkg).rglob("*.py"):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            found[".".join(parts)] = path
    return found


def import_graph() -> dict[str, set[str]]:
    """module -> the project modules it imports anywhere in its body (lazy imports included)."""
    modules = _modules()
    graph: dict[str, set[str]] = {}
    for name, path in modules.items():
        edges = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                targets = [f"{node.module}.{a.name}" if f"{node.module}.{a.name}" in modules else node.module
                           for a in node.names]
            else:
                continue
            edges |= {t for t in targets if t in modules and t != name}
        graph[name] = edges
    return graph


def _cycle(graph: dict[str, set[str]]) -> list[str] | None:
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(n: str) -> list[str] | None:
        state[n] = 1
        stack.append(n)
        for m in sorted(graph.get(n, ())):
            if state.get(m) == 1:
                return stack[stack.index(m):] + [m]
            if m not in state and (found := visit(m)):
                return found
        stack.pop()
        state[n] = 2
        return None

    for n in sorted(graph):
        if n not in state and (found := visit(n)):
            return found
    return None


def test_the_cycle_finder_finds_a_cycle():
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert _cycle({"a": {"b"}, "b": set(), "c": {"a"}}) is None


def test_imports_only_point_down():
    graph = import_graph()
    assert "g2p.history.base" in graph["g2p.history.baselines"]  # the graph sees real edges
    assert (cycle := _cycle(graph)) is None, f"import cycle (an edge back up): {' -> '.join(cycle)}"
    for module, edges in graph.items():
        if module.startswith("g2p"):
            assert not {e for e in edges if e.split(".")[0] in ("analysis", "experiments", "benchmarks")}, module
            if module not in ENTRY:
                assert not edges & ENTRY, f"{module} imports entry point(s) {sorted(edges & ENTRY)}"
        if module.startswith("analysis"):
            assert not {e for e in edges if e == "g2p.sweep" or e.startswith("experiments")}, module
        if module.startswith("experiments"):
            assert not {e for e in edges if e.startswith("analysis")}, module


def test_experiments_and_analysis_are_packaged():
    import tomllib

    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    include = cfg["packages"]["find"]["include"]
    assert {"g2p*", "experiments*", "analysis*"} <= set(include)
    data = cfg["package-data"]
    assert "*.yaml" in data["experiments"] and "*.csv" in data["analysis"]


# --- four extensions, each the files the README names ----------------------------------------------
EXTENSION = '''"""A downstream package: one history strategy and one policy, named by dotted path in their yaml."""
from dataclasses import dataclass

import numpy as np

from g2p.history.base import check_budget, check_step
from g2p.policies import PIXEL_PARADIGMS, _Base, render_pixel_answer


@dataclass(frozen=True)
class Anchor:
    """Frame 0 (where the instruction starts) and then the latest frames."""

    max_images: int = 8

    def __post_init__(self):
        check_budget(self.max_images)

    def select(self, track, t):
        t = check_step(track, t)
        latest = np.arange(t - 1, 0, -1)[: max(self.max_images - 1, 0)]
        return np.concatenate([latest, [0] if t > 0 and self.max_images else []]).astype(np.int64)


class Spin(_Base):
    """Turns left ``turns`` times, then walks forward."""

    name, paradigms = "spin", PIXEL_PARADIGMS

    def __init__(self, paradigm, turns=2):
        super().__init__(paradigm)
        self.turns = turns

    def reset(self, episode, sim):
        super().reset(episode, sim)
        self.calls = 0

    def answer(self, view):
        self.calls += 1
        return render_pixel_answer(self.paradigm, view.round, (0, 500) if self.calls <= self.turns else (500, 970),
                                   self.canvas)
'''
ADDITIONS = {
    "g2p_ext.py": EXTENSION,
    "conf/history/anchor.yaml": "name: anchor\nstrategy: g2p_ext.Anchor\nparams: {}\noverlay: true\n",
    "conf/policy/spin.yaml": "name: spin\ntarget: g2p_ext.Spin\nparams: {turns: 3}\n",
}
EDITS = {  # file -> (old, new): the new metric (one field and its value) and the new Table 3b row and column
    "g2p/metrics.py": [
        ("    reachable: bool = True  # not a metric",
         '    progress: float = metric("Prog", "max", "m", 2)\n    reachable: bool = True  # not a metric'),
        ("        reachable=reachable,\n    )", "        reachable=reachable,\n"
         "        progress=float(d[0] - d[-1]) if reachable else 0.0,\n    )"),
    ],
    "experiments/table3b_components.yaml": [
        ("columns: [r2r.success, r2r.spl, rxr.success, rxr.spl]",
         "columns: [r2r.success, r2r.spl, rxr.success, rxr.spl, r2r.progress]"),
        ("  no_trajectory: {label: w/o Trajectory Embedding, overrides: [embedding=no_trajectory]}",
         "  no_trajectory: {label: w/o Trajectory Embedding, overrides: [embedding=no_trajectory]}\n"
         "  anchor: {label: Anchor History, overrides: [history=anchor]}"),
    ],
}
CHECK = '''
import json, sys
from pathlib import Path
from g2p.config import compose_config
from g2p.evaluate import evaluate
from g2p.history import HistoryConfig
from g2p.metrics import METRICS

data, out = sys.argv[1], Path(sys.argv[2])
assert METRICS["progress"].label == "Prog"
cfg = compose_config("evaluate", ["history=anchor", "policy=spin", f"dataset.root={data}",
                                  f"dataset.scenes={data}/scenes", f"out={out}/eval", "max_steps=20", "progress=false"])
assert cfg.history == HistoryConfig("anchor", "g2p_ext.Anchor", {}, True) and cfg.policy.params == {"turns": 3}
summary = evaluate(cfg)
assert summary["complete"] and summary["progress"]["n"] == summary["episodes"], summary

from g2p.sweep import plan
from experiments import CATALOGUE
exp = next(e for e in CATALOGUE if e.name == "table3b_components")
p = plan([exp], "smoke", str(out / "runs"), datasets=("embedded_r2r",))
row = next(r for r in p.manifests[exp.name]["rows"] if r["row"] == "anchor")
assert p.stages[row["train"]].cfg.history.strategy == "g2p_ext.Anchor"

from analysis import tables
from g2p.experiment import manifest, read_manifest, write_manifests
rows = [{"dataset": "embedded_r2r", "row": r, "model": "tiny", "train_out": str(out), "eval_out": str(out / "eval")}
        for r in ("full", "anchor")]
write_manifests({exp.name: manifest(exp, "smoke", [], ["embedded_r2r"], [0], rows)}, out / "runs")
m = read_manifest(out / "runs" / "experiments" / "table3b_components-smoke.json")
t = tables.build(m["exp"], *tables.load(m), tables.paper_numbers(), "smoke")
text = tables.markdown(t)
assert "Anchor History [tiny]" in text and "R2R Prog↑" in text, text
print("extended copy ok")
'''


def _copy(dest: Path) -> None:
    for pkg in (*PACKAGES, "conf"):
        shutil.copytree(ROOT / pkg, dest / pkg, ignore=shutil.ignore_patterns("__pycache__"))


def _changed(old: Path, new: Path) -> set[str]:
    out = set()
    for path in new.rglob("*"):
        rel = path.relative_to(new)
        if path.is_file() and "__pycache__" not in rel.parts and (
                not (old / rel).exists() or not filecmp.cmp(old / rel, path, shallow=False)):
            out.add(str(rel))
    return out


@pytest.mark.slow
def test_a_strategy_a_policy_a_metric_and_a_row_each_touch_only_their_files(r2r, tmp_path):
    ext = tmp_path / "ext"
    _copy(ext)
    for rel, text in ADDITIONS.items():
        (ext / rel).write_text(text)
    for rel, edits in EDITS.items():
        body = (ext / rel).read_text()
        for old, new in edits:
            assert body.count(old) == 1, f"{rel} no longer holds {old!r}: update the extension recipe"
            body = body.replace(old, new)
        (ext / rel).write_text(body)
    assert _changed(ROOT, ext) == {"g2p_ext.py", "conf/history/anchor.yaml", "conf/policy/spin.yaml", "g2p/metrics.py",
                                   "experiments/table3b_components.yaml"}
    done = subprocess.run([sys.executable, "-c", CHECK, str(r2r), str(tmp_path / "out")], cwd=ext,
                          capture_output=True, text=True, env={**os.environ, "PYTHONPATH": str(ext)})
    assert done.returncode == 0 and "extended copy ok" in done.stdout, done.stderr[-3000:]
