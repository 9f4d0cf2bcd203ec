"""Training samples assembled on the fly from a corpus (:mod:`g2p.data.corpus`).

Item ``i`` of :class:`CorpusDataset` is row ``i`` of the corpus index: the step's RGB frame,
the history frames the chosen strategy selected (latest first, at most ``max_images``), their
trajectory dots ``uv[k, :t + 1][visible[k, :t + 1]]``, and the paradigm's target strings,
encoded by :func:`g2p.model.inputs.encode`. Episode arrays are read lazily and kept in a small
per-worker cache, so ``DataLoader`` worker processes share nothing and start fast.
"""
from __future__ import annotations

from collections import OrderedDict
from pathlib import Path

import numpy as np
import pandas as pd
from torch.utils.data import Dataset

from g2p.data.corpus import decode_frame
from g2p.model.inputs import Encoded, InputConfig, encode
from g2p.paradigms import SELECT_PIXEL

# history option (conf/history) -> (corpus column, overlay drawn)
HISTORY_OPTIONS = {
    "none": ("hist_none", True), "fixed_1": ("hist_fixed_1", True), "fixed_5": ("hist_fixed_5", True),
    "uniform": ("hist_uniform", True), "multi_frequency": ("hist_multi_frequency", True),
    "vikeymem": ("hist_vikeymem", True), "vikeymem_no_overlay": ("hist_vikeymem", False),
}
TARGETS = {
    "pixel": ("target_pixel",), "one_action": ("target_one_action",), "four_actions": ("target_four_actions",),
    "action_pixel_par": ("target_action_pixel_par",),
    "action_pixel_seq": ("target_action_pixel_seq_1", "target_action_pixel_seq_2"),
}


def history_option(name: str) -> tuple[str, bool]:
    if name not in HISTORY_OPTIONS:
        raise ValueError(f"unknown history {name!r}; choose one of {', '.join(HISTORY_OPTIONS)}")
    return HISTORY_OPTIONS[name]


class CorpusDataset(Dataset):
    def __init__(self, corpus: str | Path, tok, cfg: InputConfig, history: str = "vikeymem", max_images: int = 8,
                 rows: np.ndarray | None = None, cache_episodes: int = 8) -> None:
        self.root = Path(corpus)
        index = self.root / "index.parquet"
        if not index.exists():
            raise FileNotFoundError(f"{index} is missing: the corpus at {self.root} is not built (or its build was "
                                    f"interrupted); run `python -m g2p.data` to build or resume it")
        column, overlay = history_option(history)
        if overlay != cfg.overlay:
            raise ValueError(f"history={history} draws the overlay={overlay} but InputConfig.overlay={cfg.overlay}")
        self.column, self.tok, self.cfg, self.max_images = column, tok, cfg, max_images
        cols = ["episode_id", "step", "instruction", column, *TARGETS[cfg.paradigm]]
        table = pd.read_parquet(index, columns=cols)
        self.table = table if rows is None else table.iloc[np.asarray(rows)].reset_index(drop=True)
        self._episodes: OrderedDict[str, dict] = OrderedDict()
        self._cache = cache_episodes

    def __len__(self) -> int:
        return len(self.table)

    def answers(self, i: int) -> tuple[str, ...]:
        return self._answers(self.table.iloc[i])

    def history(self, i: int) -> np.ndarray:
        """History frame indices of sample ``i``, latest first, capped at ``max_images``."""
        return self._history(self.table.iloc[i])

    def dots(self, i: int) -> list[np.ndarray]:
        """Trajectory dots of each history frame of sample ``i``: positions ``0 .. t`` seen there."""
        return self._dots(self.table.iloc[i])

    def __getitem__(self, i: int) -> Encoded:
        row = self.table.iloc[i]
        return self._encode(row, self._answers(row), generate=False)

    def prompt(self, i: int, answers: tuple[str, ...] = ()) -> Encoded:
        """Sample ``i`` as the model sees it at inference: the chat up to an open answer turn."""
        return self._encode(self.table.iloc[i], answers, generate=True)

    def _answers(self, row) -> tuple[str, ...]:
        first, *rest = (row[c] for c in TARGETS[self.cfg.paradigm])
        return (first, *rest) if first == SELECT_PIXEL else (first,)

    def _history(self, row) -> np.ndarray:
        return np.asarray(row[self.column], dtype=np.int64)[: self.max_images]

    def _dots(self, row) -> list[np.ndarray]:
        ep, t = self._episode(row["episode_id"]), int(row["step"])
        return [ep["uv"][k, : t + 1][ep["visible"][k, : t + 1]] for k in self._history(row)]

    def _encode(self, row, answers: tuple[str, ...], generate: bool) -> Encoded:
        ep, t = self._episode(row["episode_id"]), int(row["step"])
        return encode(self.tok, self.cfg, row["instruction"], _frame(ep, t), [_frame(ep, k) for k in self._history(row)],
                      self._dots(row), answers=answers, generate=generate)

    def _episode(self, episode_id: str) -> dict:
        if episode_id in self._episodes:
            self._episodes.move_to_end(episode_id)
            return self._episodes[episode_id]
        with np.load(self.root / "episodes" / f"{episode_id}.npz") as z:
            ep = {k: z[k] for k in ("frames", "offsets", "frame_shape", "uv", "visible")}
        self._episodes[episode_id] = ep
        if len(self._episodes) > self._cache:
            self._episodes.popitem(last=False)
        return ep


def _frame(ep: dict, step: int) -> np.ndarray:
    return decode_frame(ep["frames"], ep["offsets"], ep["frame_shape"], step)
