"""Evaluation records: one file per episode, their shards, and the summary of a whole split.

Each episode's record (metrics, calls by kind, parse failures, fallbacks, policy / simulator /
wall time, the executed trajectory and the answers) is written atomically to
``{out}/records/{episode_id}.parquet``; shards are a pure function of the sorted episode ids
(:func:`shard_ids`), so any shard layout merges into one record set. When every episode of
the split is recorded, :func:`merge` writes ``records.parquet`` (all of them) and
``summary.json`` (each :data:`g2p.metrics.METRICS` entry's mean with its 95% bootstrap
interval, counts, completeness). Read by :mod:`g2p.evaluate`, the sweep and rescoring.
"""
from __future__ import annotations

import json
import logging
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from g2p.agent import EpisodeResult
from g2p.data.episodes import Episode, EpisodeSet, find_split, gt_path_of, load_split
from g2p.metrics import METRICS, SUCCESS_DISTANCE_M, bootstrap_ci, episode_metrics
from g2p.store import atomic_write, stale_temps

log = logging.getLogger(__name__)
CALL_KINDS = ("forward", "directive", "action", "select", "failed")


def shard_ids(ids: list[str], shards: int, shard: int) -> list[str]:
    """Episode ids of one shard: every ``shards``-th of the sorted ids, from ``shard``."""
    if not (shards >= 1 and 0 <= shard < shards):
        raise ValueError(f"need shards >= 1 and 0 <= shard < shards, got shard={shard} shards={shards}")
    return sorted(ids)[shard::shards]


# --- the split and how many episodes make it whole -----------------------------------------------
def open_split(root: str | Path, split: str, role: str | None = None,
               languages: list[str] | None = None) -> tuple[Path, EpisodeSet]:
    """The split's episode file and its episodes (in ``languages`` only, when given). An
    evaluation scores nDTW against the ``_gt`` file, so a split without one is refused."""
    split_file = find_split(Path(root), split, role)
    episodes = load_split(split_file, languages=None if languages is None else tuple(languages))
    if episodes.gt_source is None:
        raise FileNotFoundError(f"{split_file}: no _gt file next to it ({gt_path_of(split_file).name}); "
                                f"nDTW is scored against its locations, so evaluation needs it")
    return split_file, episodes


def first_episodes(episodes: EpisodeSet, n: int, published: dict[str, int]) -> tuple[EpisodeSet, dict[str, int]]:
    """``episodes_subset=n``: the split's first ``n`` episode ids (sorted), and the published
    counts that make it whole (none: a subset is whole when its episodes are recorded);
    ``n == 0``: the split and ``published`` unchanged."""
    if n < 0:
        raise ValueError(f"episodes_subset={n}: 0 (the whole split) or a number of episodes")
    if n == 0:
        return episodes, published
    keep = set(sorted(episodes.ids)[:n])
    return replace(episodes, episodes=[e for e in episodes.episodes if e.episode_id in keep]), {}


def required_episodes(published: dict[str, int], split: str, episodes: EpisodeSet) -> tuple[int, str | None]:
    """How many episodes a whole row has, and why the file falls short of the benchmark (None
    when it does not). ``published`` is ``dataset.episodes``: the split's count, and optionally
    a language subset's own (``"val_unseen/en-US"``); without one, the subset of a whole file
    is its own count."""
    full, n = published.get(split), len(episodes)
    short = (f"the split file holds {episodes.file_episodes} episodes, the benchmark {full}"
             if full and episodes.file_episodes < full else None)
    if episodes.languages is None:
        return max(n, full or 0), short
    subset = published.get(f"{split}/{','.join(sorted(episodes.languages))}")
    if subset and n < subset:
        return subset, f"the {','.join(episodes.languages)} subset holds {n} episodes, the benchmark {subset}"
    return max(n, subset or 0), short


def episode_record(res: EpisodeResult, e: Episode, reference: np.ndarray, sim, dtw: str = "exact") -> dict:
    """The stored record of one episode (metrics recomputable from its ``trajectory``)."""
    m = episode_metrics(res.positions, reference, res.called_stop, lambda q: sim.geodesic_distance(q, e.goal),
                        dtw_method=dtw)
    calls = {f"calls_{k}": int(res.calls.get(k, 0)) for k in CALL_KINDS}
    return {
        "episode_id": e.episode_id, "scene_id": e.scene_id, **asdict(m), "called_stop": res.called_stop,
        "steps": res.steps, "decisions": res.decisions, "calls": int(sum(res.calls.values())), **calls,
        "calls_repeated": res.repeated,
        "parse_failures": int(sum(res.failures.values())), "failures": json.dumps(dict(res.failures)),
        "fallbacks": json.dumps(dict(res.fallbacks)), "policy_s": res.policy_s, "sim_s": res.sim_s,
        "wall_s": res.wall_s, "harness_s": max(res.wall_s - res.policy_s - res.sim_s, 0.0),
        "trajectory": res.positions.astype(np.float64).ravel().tolist(), "headings": list(res.headings),
        "actions": list(res.actions), "answers": json.dumps(res.answers), "dtw": dtw,
    }


def write_record(path: Path, rec: dict) -> None:
    """Write one episode's record atomically: one row, straight through pyarrow (pandas' frame
    and conversion took 12 ms of every record; this takes 4)."""
    atomic_write(path, lambda p: pq.write_table(_row(rec), p))


def _row(rec: dict) -> pa.Table:
    """A record as the one-row table its file holds."""
    return pa.Table.from_pylist([rec])


def record_files(out: Path) -> list[Path]:
    """An evaluation's episode records (``records/{episode_id}.parquet``), sorted; not a record
    another shard is writing at this moment (:func:`g2p.store.atomic_write`'s hidden temp file)."""
    return sorted(f for f in (Path(out) / "records").glob("*.parquet") if not f.name.startswith("."))


def merge(out: Path, episodes: EpisodeSet, published: dict[str, int], split: str,
          fresh: dict[str, dict] | None = None) -> dict:
    """Merge the per-episode records; write ``records.parquet`` and ``summary.json`` when complete:
    every episode of the split recorded, and the split itself whole (``published``:
    ``dataset.episodes``, the benchmark's counts, e.g. 1,839 R2R-CE val_unseen episodes; a
    subset file is not whole; :func:`required_episodes`). ``fresh``: records this process has
    just written (by episode id), taken as they are instead of read back (3.7 s of 1,000 files)."""
    expected = episodes.ids
    required, short = required_episodes(published, split, episodes)
    files = record_files(out)
    have = {f.stem for f in files}
    missing, extra = sorted(set(expected) - have), sorted(have - set(expected))
    if extra:
        raise ValueError(f"{out}/records holds {len(extra)} episodes not in the split (e.g. {extra[:3]}); it was "
                         f"written for another dataset: use a new out folder")
    total = max(len(expected), required)
    summary = {"episodes": len(have), "expected": total,
               "complete": not missing and len(have) >= total and short is None, "missing": missing[:20]}
    if len(expected) < total and short is None:
        short = f"the split file holds {len(expected)} episodes, the benchmark {total}"
    if short:
        summary["reason"] = short
    if not summary["complete"]:
        log.info("%d of %d episodes recorded%s", len(have), total, f" ({short})" if short
                 else "; rerun (any shard layout) to finish")
        atomic_write(out / "summary.json", lambda p: p.write_text(json.dumps(summary, indent=1)))
        return summary
    for stale in stale_temps(out / "records"):  # complete: no shard writes here any more
        stale.unlink(missing_ok=True)
    # pyarrow's reader, then one conversion: ~3x faster than a pandas frame per file (1,000 files: ~9 s -> ~3 s)
    fresh = fresh or {}
    rows = [_row(fresh[f.stem]) if f.stem in fresh else pq.ParquetFile(f).read() for f in files]
    table = pa.concat_tables(rows, promote_options="permissive").to_pandas()
    table = table.sort_values("episode_id", ignore_index=True)
    atomic_write(out / "records.parquet", lambda p: table.to_parquet(p, index=False))
    summary.update(summarise(table))
    atomic_write(out / "summary.json", lambda p: p.write_text(json.dumps(summary, indent=1)))
    return summary


UNASKED = ("calls_repeated", "calls_remembered")  # the record's counts of calls answered without asking the policy


def policy_s_per_call(table: pd.DataFrame) -> float:
    """Policy seconds per call actually made: calls answered by repetition (``calls_repeated``) or
    from the episode's earlier answers (``calls_remembered``, :class:`g2p.policies.VLMPolicy`;
    either absent from records written before it) asked no model."""
    unasked = sum(table[c].fillna(0).sum() for c in UNASKED if c in table)
    return float(table["policy_s"].sum() / max(table["calls"].sum() - unasked, 1))


def summarise(table: pd.DataFrame, resamples: int = 1000, seed: int = 0) -> dict:
    """Means and 95% bootstrap intervals of the episode metrics; NE over reachable episodes
    only (an unreachable goal has NE = inf: counted in ``unreachable`` instead)."""
    out = {}
    for k in (m for m, spec in METRICS.items() if spec.summarised):
        x = table[k].to_numpy(dtype=np.float64)
        x = x[np.isfinite(x)]
        out[k] = ({"mean": float(x.mean()), "ci95": list(bootstrap_ci(x, resamples, seed)), "n": int(len(x))} if len(x)
                  else {"mean": None, "ci95": None, "n": 0})
    out["unreachable"] = int((~table["reachable"]).sum())
    out["parse_failure_rate"] = float(table["parse_failures"].sum() / max(table["calls"].sum(), 1))
    fallbacks: dict[str, int] = {}
    for f in table["fallbacks"]:
        for name, n in json.loads(f).items():
            fallbacks[name] = fallbacks.get(name, 0) + n
    out["fallbacks"] = fallbacks
    out["policy_s_per_call"] = policy_s_per_call(table)
    out["policy_s_per_episode"] = float(table["policy_s"].mean())
    out["harness_ms_per_decision"] = float(1000 * table["harness_s"].sum() / max(table["decisions"].sum(), 1))
    out["success_distance_m"] = SUCCESS_DISTANCE_M
    out["dtw"] = sorted(set(table["dtw"])) if "dtw" in table else ["exact"]
    return out


