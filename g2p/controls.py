"""Instruction controls: what a model that reads the instruction must lose (issue 14).

``instructions=original|shuffled|blank`` on an evaluation replaces every episode's instruction
before the policy sees it; the episode itself (start, goal, reference path, success rule) is
unchanged, so a row under a control is paired episode by episode with the original row.

* ``shuffled``: each episode gets the instruction of an episode on *another trajectory* (R2R
  has three instructions per path; one of the same path would still be right). Trajectories
  are put in a random cycle drawn with ``seed`` and each takes the next one's instructions, so
  no episode keeps a valid description and every instruction is used.
* ``blank``: the empty instruction.

A policy that ignores the text scores the same under both; the Claims section tests the drop.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from g2p.data.episodes import EpisodeSet, Instruction

CONTROLS = ("original", "shuffled", "blank")


def control_instructions(episodes: EpisodeSet, mode: str, seed: int = 0) -> EpisodeSet:
    """``episodes`` with their instructions replaced by the control ``mode``."""
    if mode not in CONTROLS:
        raise ValueError(f"instructions={mode!r} is not a control; choose one of {', '.join(CONTROLS)}")
    if mode == "original":
        return episodes
    if mode == "blank":
        return replace(episodes, episodes=[replace(e, instruction=Instruction("")) for e in episodes.episodes])
    groups: dict[str, list[int]] = {}
    for i, e in enumerate(episodes.episodes):
        groups.setdefault(str(e.trajectory_id), []).append(i)
    if len(groups) < 2:
        raise ValueError(f"instructions=shuffled needs episodes on at least two trajectories; {episodes.source} "
                         f"has {len(groups)}")
    order = [list(groups)[k] for k in np.random.default_rng(seed).permutation(len(groups))]
    source = {}
    for k, traj in enumerate(order):
        donors = groups[order[(k + 1) % len(order)]]
        for j, i in enumerate(groups[traj]):
            source[i] = donors[j % len(donors)]
    return replace(episodes, episodes=[replace(e, instruction=episodes.episodes[source[i]].instruction)
                                       for i, e in enumerate(episodes.episodes)])
