"""History image strategies of Table 3a: which past frames the VLM sees at step t.

Each strategy is a small dataclass registered by name. ``select(track, t)`` returns the
indices of at most ``max_images`` frames before ``t``, latest first (the App. A prompt lists
history images "(latest), ..., (oldest)").

A ``conf/history/*.yaml`` option is a :class:`HistoryConfig`: the strategy, its parameters
and whether the past trajectory is drawn onto the frames (:mod:`g2p.history.overlay`).
:meth:`HistoryConfig.build` is the one place an option becomes a strategy, for the training
samples (:class:`g2p.model.dataset.CorpusDataset`) and the agent at evaluation
(:class:`g2p.policies.VLMPolicy`) alike, with the same ``max_images``: both select the same
frames of the same trajectory. A new strategy is one registered class here and one yaml.

=====================  ============================================  ==================
name                   frames                                        Table 3a row
=====================  ============================================  ==================
``none``               none                                          w/o History Images
``fixed_interval``     t-n, t-2n, ...                                Fixed-Interval (n)
``uniform``            evenly spaced over [0, t-1]                   Uniform History
``multi_frequency``    dense recent frames + sparse older frames     Different Frequency
``vikeymem``           visibility-aware keyframes (App. D, Alg. 1)   ViKeyMem
=====================  ============================================  ==================
"""
from __future__ import annotations

from g2p.history import baselines, vikeymem  # noqa: F401  (registers the built-in strategies)
from g2p.history.base import STRATEGIES, HistoryConfig, HistoryStrategy, build_history, register

__all__ = ["STRATEGIES", "HistoryConfig", "HistoryStrategy", "build_history", "register"]
