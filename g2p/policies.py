"""Policies behind one interface (:class:`g2p.agent.Policy`): each answers a text in the
paradigm's language, so the agent parses every policy's answers the same way.

=================  ===========================================================================
``vlm``            the trained Goal2Pixel VLM (:class:`VLMPolicy`), history from the agent's
                   own executed trajectory with the configured strategy
``oracle_pixel``   the GT pixel label (Sec. 3.2's rule, :func:`g2p.labels.pixel_target_at`) of
                   the current view against the privileged shortest path to the goal: the upper
                   bound of the pixel interface (pixel, action_pixel_par, action_pixel_seq)
``oracle_action``  the follower's next action(s) to the goal: the upper bound of the action
                   interface (one_action; four_actions peeks four follower steps ahead and
                   restores the pose)
``noisy_oracle``   an oracle with Gaussian pixel noise (``pixel_sigma``, in 000-999 units) and a
                   ``flip_rate``: a directive (or, for action paradigms, an action) is replaced by a
                   uniformly chosen different one; seeded by the episode id. ``window=canvas``
                   lets a jittered pixel land on a directive pad (a forward answer near the
                   image's bottom edge can become STOP), ``window=rgb`` keeps it in the image
``random``         a uniformly random well-formed answer, seeded by the episode id
``forward_only``   always forward: the pixel (500, 970), or ``Forward``
``half_oracle``    a diagnostic (pixel paradigm): ``oracle=region`` takes the GT region and the
                   VLM's forward pixel, ``oracle=pixel`` the VLM's region and the GT forward pixel,
                   ``oracle=stop`` the GT's turns and pixels and the VLM's STOP
``dagger``         DAgger's rollout policy (pixel paradigm): ``oracle_pixel``'s answer with
                   probability ``beta`` at each call, else the VLM's; what
                   :mod:`g2p.data.onpolicy` labels into on-policy corpus rows
``vlm_ensemble``   several trained VLMs deciding together by the region rule (a research option:
                   the members' mean directive probabilities and mean forward pixel)
``clock_oracle``   a diagnostic (pixel paradigm): the GT's turns and forward pixels with STOP by a
                   blind clock, at the first call after ``stop_at`` low-level actions (chosen on
                   the train corpus by :func:`clock_stop_step`); what reading progress as a step
                   count, and everything else right, scores
=================  ===========================================================================

A ``conf/policy/*.yaml`` option names its class (registered here, or a dotted class path)
and its ``params``; :func:`build_policy` calls the class's ``from_config(cfg, **params)``. A
new policy is one class with that classmethod and one yaml.
"""
from __future__ import annotations

import copy
import zlib
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import pandas as pd

from g2p.agent import View
from g2p.canvas import COORD_MAX, DIRECTIVE_COORDS, FORWARD_FALLBACK, Canvas, Region, format_coordinate
from g2p.data.episodes import Episode
from g2p.labels import Action, LabelConfig
from g2p.memo import ByContent, digest
from g2p.metrics import SUCCESS_DISTANCE_M
from g2p.oracle import follower_actions, oracle_pixel_target
from g2p.paradigms import (ACTION_PARADIGMS, ACTION_WORDS, DIGIT, PIXEL_PARADIGMS, output_forms, parse_output,
                            pixel_answer)
from g2p.registry import Registry
from g2p.sim.protocol import Simulator

# the pixel paradigm's directive answers, in the order the region rule and its scores use
DIRECTIVE_ANSWERS = [format_coordinate(DIRECTIVE_COORDS[c]) for c in (Region.LEFT, Region.RIGHT, Region.STOP)]
POLICIES = Registry("policy")


def render_pixel_answer(paradigm: str, round_: int, coord: tuple[int, int], canvas: Canvas) -> str:
    """A canvas coordinate as ``paradigm``'s answer (its region decides the action words)."""
    return pixel_answer(paradigm, round_, canvas.region_of(coord), coord)


def walk_on(coord: tuple[int, int], canvas: Canvas) -> tuple[int, int]:
    """An oracle's coordinate with its STOP replaced by the forward fallback pixel: what a policy
    whose STOP is decided elsewhere (``clock_oracle``, ``half_oracle oracle=stop``) does where the
    oracle alone would stop."""
    return FORWARD_FALLBACK if canvas.region_of(coord) == Region.STOP else coord


def _seed(name: str, episode: Episode) -> int:
    return zlib.crc32(f"{name}:{episode.episode_id}".encode())


class _Base:
    name = "base"
    needs_frames = False
    deterministic = False  # the same view, the same answer (g2p.agent: a stuck episode is completed unasked)
    parallel = True  # may run in forked evaluation workers
    paradigms: tuple[str, ...] = ()

    @classmethod
    def from_config(cls, cfg, **params):
        """The policy an evaluation config (:class:`g2p.config.EvalConfig`) asks for."""
        return cls(cfg.paradigm.name, **params)

    @classmethod
    def check(cls, **params) -> None:
        """Fail before an evaluation writes anything when the policy cannot be built."""

    @classmethod
    def identity(cls, **params) -> dict:
        """What provenance records about the policy beyond its config (a checkpoint's hash)."""
        return {}

    def __init__(self, paradigm: str, canvas: Canvas = Canvas()) -> None:
        if paradigm not in self.paradigms:
            raise ValueError(f"policy {self.name!r} answers {', '.join(self.paradigms)}, not paradigm={paradigm!r}")
        self.paradigm, self.canvas = paradigm, canvas
        self.sim: Simulator | None = None
        self.episode: Episode | None = None

    def reset(self, episode: Episode, sim: Simulator) -> None:
        self.episode, self.sim = episode, sim


@POLICIES.register("oracle_pixel")
class OraclePixel(_Base):
    name, paradigms = "oracle_pixel", PIXEL_PARADIGMS
    deterministic = True

    def __init__(self, paradigm: str, canvas: Canvas = Canvas(), label: LabelConfig = LabelConfig()) -> None:
        super().__init__(paradigm, canvas)
        self.label = label

    def coord(self, view: View) -> tuple[int, int]:
        return tuple(int(x) for x in oracle_pixel_target(self.sim, view.obs, self.episode.goal, self.canvas,
                                                         self.label).coord[0])

    def answer(self, view: View) -> str:
        return render_pixel_answer(self.paradigm, view.round, self.coord(view), self.canvas)


@POLICIES.register("oracle_action")
class OracleAction(_Base):
    name, paradigms = "oracle_action", ACTION_PARADIGMS
    deterministic = True

    def actions(self, view: View) -> list[Action]:
        return follower_actions(self.sim, self.episode.goal, 1 if self.paradigm == "one_action" else 4)

    def answer(self, view: View) -> str:
        return ",".join(ACTION_WORDS[a] for a in self.actions(view))


@POLICIES.register("noisy_oracle")
class NoisyOracle(_Base):
    name, paradigms = "noisy_oracle", PIXEL_PARADIGMS + ACTION_PARADIGMS

    def __init__(self, paradigm: str, canvas: Canvas = Canvas(), pixel_sigma: float = 20.0, flip_rate: float = 0.1,
                 window: str = "canvas") -> None:
        super().__init__(paradigm, canvas)
        if pixel_sigma < 0 or not 0 <= flip_rate <= 1:
            raise ValueError(f"noisy_oracle needs pixel_sigma >= 0 and flip_rate in [0, 1], got {pixel_sigma}, {flip_rate}")
        if window not in ("canvas", "rgb"):
            raise ValueError(f"noisy_oracle window={window!r}: choose canvas (a jittered pixel may land on a directive "
                             f"pad) or rgb (it is kept inside the RGB image)")
        self.sigma, self.flip = pixel_sigma, flip_rate
        self.lo, self.hi = canvas.rgb_cells if window == "rgb" else (0, COORD_MAX)
        self.inner = (OracleAction if paradigm in ACTION_PARADIGMS else OraclePixel)(paradigm, canvas)

    def reset(self, episode: Episode, sim: Simulator) -> None:
        super().reset(episode, sim)
        self.inner.reset(episode, sim)
        self.rng = np.random.default_rng(_seed(self.name, episode))

    def answer(self, view: View) -> str:
        if self.paradigm in ACTION_PARADIGMS:
            acts = [self._flip(a, list(Action)) for a in self.inner.actions(view)]
            return ",".join(ACTION_WORDS[a] for a in acts)
        if view.round == 2:  # the pixel of a Select_Pixel decision: noise only
            return render_pixel_answer(self.paradigm, 2, self._jitter(self.inner.coord(view)), self.canvas)
        coord = self.inner.coord(view)
        region = self.canvas.region_of(coord)
        if region == Region.RGB:
            coord = self._jitter(coord)
        else:
            coord = DIRECTIVE_COORDS[self._flip(region, list(DIRECTIVE_COORDS))]
        return render_pixel_answer(self.paradigm, view.round, coord, self.canvas)

    def _jitter(self, coord: tuple[int, int]) -> tuple[int, int]:
        noisy = np.rint(np.asarray(coord) + self.rng.normal(0.0, self.sigma, 2))
        return tuple(int(x) for x in np.clip(noisy, self.lo, self.hi))

    def _flip(self, value, choices: list):
        if self.rng.random() >= self.flip:
            return value
        others = [c for c in choices if c != value]
        return others[int(self.rng.integers(len(others)))]


@POLICIES.register("random")
class RandomPolicy(_Base):
    name, paradigms = "random", PIXEL_PARADIGMS + ACTION_PARADIGMS

    def reset(self, episode: Episode, sim: Simulator) -> None:
        super().reset(episode, sim)
        self.rng = np.random.default_rng(_seed(self.name, episode))

    def answer(self, view: View) -> str:
        forms = output_forms(self.paradigm, view.round)
        form = forms[int(self.rng.integers(len(forms)))]
        return "".join(str(int(self.rng.integers(10))) if ch == DIGIT else ch for ch in form)


@POLICIES.register("forward_only")
class ForwardOnly(_Base):
    name, paradigms = "forward_only", PIXEL_PARADIGMS + ACTION_PARADIGMS
    deterministic = True

    def answer(self, view: View) -> str:
        if self.paradigm in ACTION_PARADIGMS:
            return ",".join(["Forward"] * (4 if self.paradigm == "four_actions" else 1))
        return render_pixel_answer(self.paradigm, view.round, FORWARD_FALLBACK, self.canvas)


@POLICIES.register("vlm")
@dataclass
class VLMPolicy:
    """The trained model: the current view plus history frames chosen by ``history`` (the
    strategy training used, :meth:`g2p.history.HistoryConfig.build`) from the executed
    trajectory, with its dots, encoded exactly as in training, greedy-decoded.

    ``decode="region"`` (pixel paradigm, constrained) decides by
    :func:`g2p.model.decode.region_first` instead: STOP where its exact answer's probability is
    at least ``stop_threshold``, a turn where its answer's is at least ``turn_threshold``, else
    the greedy pixel inside the RGB image; a deviation from greedy decoding that every row
    using it must state, its thresholds chosen on val_seen. ``turns="pooled"`` decides the two
    turns together: a turn where their summed probability is at least ``turn_threshold``,
    towards the more probable side (a model unsure of the side still turns).

    Both rules are argmax decisions of the input, so an input this episode has been answered
    before gets that answer again without the model (``calls_remembered`` in its record, next to
    ``calls``; a model turning in place asks the views of its last circle again: 95 % of a cpu
    preset's calls). The input is the chat exactly (:func:`_chat_key`: its text and every image by
    content); a remembered call is not encoded either."""

    model: object
    tok: object
    input_cfg: object  # g2p.model.inputs.InputConfig
    history: object  # g2p.history.HistoryStrategy
    constrained: bool = True
    decode: str = "greedy"  # greedy | region
    stop_threshold: float = 0.5
    turn_threshold: float = 0.5
    digits: str = "argmax"  # with decode=region: argmax | mean (g2p.model.decode._decode's mean_digits)
    turns: str = "each"  # with decode=region: each (a turn on its own probability) | pooled (the two summed)
    name = "vlm"
    needs_frames = True
    deterministic = True  # greedy and the region rule are argmax decisions of the same input
    parallel = False  # one model per process; batch episodes instead (batch=N)

    @classmethod
    def from_config(cls, cfg, checkpoint: str, constrained: bool = True, decode: str = "greedy",
                    stop_threshold: float = 0.5, turn_threshold: float = 0.5, digits: str = "argmax",
                    turns: str = "each") -> "VLMPolicy":
        import torch

        from g2p.config import model_inputs
        from g2p.model.tokenizer import load_tokenizer
        from g2p.model.vlm import load_model

        model = load_model(replace(cfg.model, path=str(cls._checkpoint(checkpoint)))).eval()
        if torch.cuda.is_available():
            model = model.cuda()
        icfg = model_inputs(cfg)
        return cls(model, load_tokenizer(), icfg, cfg.history.build(cfg.max_images), constrained, decode,
                   stop_threshold, turn_threshold, digits, turns)

    @classmethod
    def check(cls, checkpoint: str | None = None, **_) -> None:
        cls._checkpoint(checkpoint)

    @classmethod
    def identity(cls, checkpoint: str | None = None, **_) -> dict:
        from g2p.provenance import checkpoint_identity

        return {"checkpoint": checkpoint_identity(checkpoint)}

    @staticmethod
    def _checkpoint(checkpoint: str | None) -> Path:
        ckpt = Path(str(checkpoint))
        if not (ckpt / "config.json").exists():
            raise FileNotFoundError(f"policy.params.checkpoint={ckpt} holds no model; train it first (python -m "
                                    f"g2p.train with the same model/paradigm/history/loss/embedding) or point "
                                    f"policy.params.checkpoint at one")
        return ckpt

    def __post_init__(self) -> None:
        from g2p.model.decode import OutputGrammar, PromptPrefix, greedy
        from g2p.model.inputs import collate, encode_chat, prompt_prefix, trajectory_chat
        from g2p.model.tokenizer import digit_token_ids

        if self.decode not in ("greedy", "region"):
            raise ValueError(f"policy.params.decode={self.decode!r}: choose greedy or region")
        if self.digits not in ("argmax", "mean") or (self.digits == "mean" and self.decode != "region"):
            raise ValueError(f"policy.params.digits={self.digits!r}: argmax, or mean with decode=region")
        if self.turns not in ("each", "pooled") or (self.turns == "pooled" and self.decode != "region"):
            raise ValueError(f"policy.params.turns={self.turns!r}: each, or pooled with decode=region")
        if self.decode == "region":
            if self.input_cfg.paradigm != "pixel" or not self.constrained:
                raise ValueError(f"policy.params.decode=region decides the pixel paradigm's regions under constrained "
                                 f"decoding; this run is paradigm {self.input_cfg.paradigm!r}, constrained="
                                 f"{self.constrained}: use decode=greedy")
            for key in ("stop_threshold", "turn_threshold"):
                if not 0 < getattr(self, key) <= 1:
                    raise ValueError(f"policy.params.{key}={getattr(self, key)!r} must be a probability in (0, 1]")
            self._region = self._region_rule()
        self._grammar, self._greedy, self._collate = OutputGrammar, greedy, collate
        self._encode, self._chat = encode_chat, trajectory_chat
        self.grammars: dict[int, object] = {}
        self._prompt_prefix, self.prefix_ids = PromptPrefix, prompt_prefix(self.tok, self.input_cfg)
        self.volatile = tuple(digit_token_ids(self.tok))  # a lead ends before a digit (a stated step count)
        self.prefix = None  # the prompt prefix's cached states, built at the first decision
        self.features = ByContent(lambda t: t.element_size() * t.nelement(), 128 << 20)  # shared by forks
        self.reset(None, None)

    def reset(self, episode: Episode | None, sim: Simulator | None) -> None:
        self.episode = episode
        self.memory: dict[bytes, str] = {}  # this episode's answers by input (see the class docstring)
        self.remembered = 0  # calls answered from it

    def episode_stats(self) -> dict:
        """What the episode's record adds: the calls answered from the episode's earlier answers."""
        return {"calls_remembered": self.remembered}

    def answer(self, view: View) -> str:
        return self.answer_all([self], [view])[0]

    def fork(self) -> "VLMPolicy":
        """An instance for a concurrent episode, sharing the model (nothing here is per episode)."""
        return copy.copy(self)

    @staticmethod
    def answer_all(policies: list["VLMPolicy"], views: list[View]) -> list[str]:
        """The views of concurrent episodes (:func:`g2p.agent.run_episodes`), one batched forward
        pass and constrained decode per round; the answers in the views' order."""
        self, out = policies[0], [""] * len(views)
        for round_ in sorted({v.round for v in views}):
            idx = [i for i, v in enumerate(views) if v.round == round_]
            chats = [self._chat(self.input_cfg, self.history, views[i].episode.instruction.text, views[i].obs.rgb,
                                views[i].trajectory, views[i].answers) for i in idx]
            keys = [_chat_key(c, round_) if self.deterministic else None for c in chats]
            todo = [j for j, (i, k) in enumerate(zip(idx, keys)) if k not in policies[i].memory]
            samples = [self._encode(self.tok, self.input_cfg, chats[j], generate=True) for j in todo]
            asked = dict(zip(todo, self.decide(samples, round_) if todo else ()))
            for j, (i, key) in enumerate(zip(idx, keys)):
                p = policies[i]
                if j in asked:
                    out[i] = asked[j]
                    if key is not None:
                        p.memory[key] = out[i]
                else:
                    out[i], p.remembered = p.memory[key], p.remembered + 1
        return out

    def weights_changed(self) -> None:
        """The model was trained since the last decision (the held-out curve): the cached prefix
        states and visual features are of the old weights. Said explicitly: parameter version
        counters cannot tell, as a fused optimizer step updates the weights without bumping them."""
        self.prefix = None
        self.features.clear()
        self.memory.clear()

    def visual_features(self, samples: list, pixel_values) -> object:
        """The batch's visual features in image order: a keyed image (a history frame with its
        dots, :attr:`g2p.model.inputs.Encoded.image_keys`) whose features are kept is not put
        through the vision tower again (three in four history frames repeat from one decision
        to the next); the rest go through it together."""
        import torch

        keys = [k for s in samples for k in (s.image_keys or (None,) * s.n_images)]
        feats = [self.features.get(k) if k is not None else None for k in keys]
        todo = [i for i, f in enumerate(feats) if f is None]
        if todo:
            with torch.no_grad():
                new = self.model.visual_features(pixel_values[todo].to(self.model.device))
            for i, f in zip(todo, new):
                feats[i] = f
                if keys[i] is not None:  # a copy, not a view: a kept view would hold the whole batch's tensor
                    feats[i] = f.clone()
                    self.features.put(keys[i], feats[i])
        return torch.stack(feats)

    def decide(self, samples: list, round_: int) -> list[str]:
        """Greedy answers to encoded samples of one round, in one left-padded batch (also
        :mod:`g2p.serve`'s batched forward pass)."""
        batch, grammar = self._batch(samples, round_)
        if self.decode == "region":
            return self._region_first(batch, grammar)
        return self._greedy(self.model, batch, self.tok, grammar, scores=False, prefix=self.prefix).texts

    def prefilled(self, samples: list) -> tuple:
        """The :func:`g2p.model.decode.prefill` state of encoded samples of round 1, for a caller
        that reads both the directive scores and the answer state (its last hidden state, ``[3]``:
        what the progress and heading readouts read) from one prefill."""
        from g2p.model.decode import prefill

        batch, _ = self._batch(samples, 1)
        return prefill(self.model, {k: v.to(self.model.device) for k, v in batch.items()}, self.prefix)

    def directive_logprobs(self, samples: list, state: tuple | None = None) -> "np.ndarray":
        """``(samples, 3)``: the log-probability of TURN_LEFT's, TURN_RIGHT's and STOP's exact
        answer to each encoded sample (pixel paradigm, round 1), as the region rule scores them
        (:func:`g2p.model.decode.answer_scores`; a forward pixel holds the rest); ``state``: the
        samples' :meth:`prefilled` state, if the caller has it."""
        from g2p.model.decode import OutputGrammar, answer_scores

        if self.input_cfg.paradigm != "pixel":
            raise ValueError(f"directive scores are the pixel paradigm's codes; this policy answers "
                             f"{self.input_cfg.paradigm!r}")
        state = state if state is not None else self.prefilled(samples)
        grammar = self.grammars.get(1) if self.constrained else None
        if grammar is None:  # unconstrained decoding: the scores are still the grammar's
            grammar = self.grammars.setdefault(1, OutputGrammar(self.tok, "pixel"))
        return answer_scores(self.model, state, self.tok, grammar, DIRECTIVE_ANSWERS).cpu().numpy()

    def _batch(self, samples: list, round_: int) -> tuple[dict, object]:
        """The samples as one left-padded batch with their visual features, and the round's
        grammar (None when unconstrained)."""
        if self.constrained and round_ not in self.grammars:
            self.grammars[round_] = self._grammar(self.tok, self.input_cfg.paradigm, round_)
        batch = self._collate(samples, self.tok.pad_token_id, left_pad=True)
        batch["image_features"] = self.visual_features(samples, batch["pixel_values"])
        if self.prefix is None:
            self.prefix = self._prompt_prefix(self.model, self.prefix_ids, self.volatile)
        return batch, self.grammars.get(round_) if self.constrained else None

    def _region_rule(self) -> dict:
        """:func:`g2p.model.decode.region_first`'s fixed arguments: the directive codes, their
        thresholds and the RGB image's digit window."""
        from g2p.model.decode import DigitWindow
        from g2p.model.tokenizer import digit_token_ids

        lo, hi = self.input_cfg.canvas.rgb_cells
        return dict(directives=DIRECTIVE_ANSWERS,
                    thresholds=[self.turn_threshold, self.turn_threshold, self.stop_threshold],
                    window=DigitWindow(tuple(int(x) for x in lo), tuple(int(x) for x in hi),
                                       tuple(digit_token_ids(self.tok))),
                    mean_digits=self.digits == "mean", pooled=(0, 1) if self.turns == "pooled" else ())

    def _region_first(self, batch, grammar) -> list[str]:
        from g2p.model.decode import region_first

        return region_first(self.model, batch, self.tok, grammar, prefix=self.prefix, **self._region).texts


def _chat_key(c, round_: int) -> bytes:
    """A chat's content key, all its encoded sample depends on besides the policy's tokenizer and
    input settings: the round, the user turns and answers, and each image by its key where it
    has one (a history frame: the key fixes its dots and mask too), else by its pixels and mask."""
    images = []
    for key, image, mask in zip(c.keys or [None] * len(c.images), c.images, c.trajectory):
        images += [key] if key is not None else [image, mask]
    return digest(round_, len(c.users), *c.users, len(c.answers), *c.answers, *images)


@POLICIES.register("vlm_ensemble")
@dataclass
class VLMEnsemble(VLMPolicy):
    """Several trained models deciding each call together by the region rule (``decode=region``;
    a research option, not the paper's, docs/cpu_instrument.md section 37): a directive's
    probability is the members' mean and the forward pixel the mean of their pixels
    (:func:`g2p.model.decode.region_first_mean`). ``checkpoints``: two or more models trained
    with this run's inputs (prompt, history, canvas), since each call is encoded once for all of
    them; every other parameter is ``vlm``'s. Each member keeps its own visual features and
    prompt prefix; the answers are remembered per episode as ``vlm``'s are."""

    members: tuple = ()
    name = "vlm_ensemble"

    @classmethod
    def from_config(cls, cfg, checkpoints=None, constrained: bool = True, decode: str = "region",
                    stop_threshold: float = 0.5, turn_threshold: float = 0.5, digits: str = "argmax",
                    turns: str = "each") -> "VLMEnsemble":
        cls.check(checkpoints)
        members = [VLMPolicy.from_config(cfg, c, constrained, decode, stop_threshold, turn_threshold, digits, turns)
                   for c in checkpoints]
        m = members[0]
        return cls(m.model, m.tok, m.input_cfg, m.history, constrained, decode, stop_threshold, turn_threshold,
                   digits, turns, tuple(members))

    @classmethod
    def check(cls, checkpoints=None, **_) -> None:
        if isinstance(checkpoints, str) or not checkpoints or len(checkpoints) < 2:
            raise ValueError(f"policy.params.checkpoints={checkpoints!r}: name two or more trained models, e.g. "
                             f"policy.params.checkpoints=[runs/a/model,runs/b/model] (one model: policy=vlm)")
        for c in checkpoints:
            VLMPolicy.check(c)

    @classmethod
    def identity(cls, checkpoints=None, **_) -> dict:
        return {"checkpoints": [VLMPolicy.identity(c)["checkpoint"] for c in checkpoints]}

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.decode != "region":
            raise ValueError(f"policy.params.decode={self.decode!r}: an ensemble decides by the region rule, "
                             f"decode=region")

    def weights_changed(self) -> None:
        super().weights_changed()
        for m in self.members:
            m.weights_changed()

    def directive_logprobs(self, samples: list, state: tuple | None = None) -> "np.ndarray":
        """The members' mean directive probabilities, as :meth:`decide` scores them (``state``: one
        model's prefill cannot serve several, so there is none to pass)."""
        import torch

        from g2p.model.decode import mean_logprob

        if state is not None:
            raise ValueError("an ensemble prefills each member itself: call directive_logprobs(samples)")
        return mean_logprob([torch.from_numpy(m.directive_logprobs(samples)) for m in self.members]).numpy()

    def decide(self, samples: list, round_: int) -> list[str]:
        from g2p.model.decode import region_first_mean

        batches = [m._batch(samples, round_) for m in self.members]
        return region_first_mean([(m.model, b, m.prefix) for m, (b, _) in zip(self.members, batches)], self.tok,
                                 batches[0][1], **self._region).texts


class _LearnedWithOracle(_Base):
    """A policy of the pixel paradigm that combines the trained VLM (every parameter but its own
    is ``vlm``'s) with ``oracle_pixel``. A subclass names its own parameter (``own``), checks it
    (the static ``_check_own``, which raises ``ValueError`` naming the bad value) and answers
    (the static ``answer_all``)."""

    paradigms, own = ("pixel",), ""
    needs_frames, parallel = True, False

    @classmethod
    def from_config(cls, cfg, **params) -> "_LearnedWithOracle":
        value = params.pop(cls.own, None)
        cls._check_own(value)
        learned = VLMPolicy.from_config(cfg, **cls._learned_params(value, params))
        return cls(cfg.paradigm.name, learned, value, learned.input_cfg.canvas)

    @classmethod
    def _learned_params(cls, value, params: dict) -> dict:
        return params

    @classmethod
    def check(cls, **params) -> None:
        cls._check_own(params.pop(cls.own, None))
        VLMPolicy.check(**params)

    @classmethod
    def identity(cls, **params) -> dict:
        params.pop(cls.own, None)
        return VLMPolicy.identity(**params)

    def __init__(self, paradigm: str, learned: "VLMPolicy", canvas: Canvas = Canvas()) -> None:
        super().__init__(paradigm, canvas)
        self.learned, self.gt = learned, OraclePixel(paradigm, canvas)

    def reset(self, episode: Episode, sim: Simulator) -> None:
        super().reset(episode, sim)
        self.gt.reset(episode, sim)
        self.learned.reset(episode, sim)

    def fork(self) -> "_LearnedWithOracle":
        return type(self)(self.paradigm, self.learned.fork(), getattr(self, self.own), self.canvas)

    def episode_stats(self) -> dict:
        return self.learned.episode_stats()

    def answer(self, view: View) -> str:
        return self.answer_all([self], [view])[0]


@POLICIES.register("half_oracle")
class HalfOracle(_LearnedWithOracle):
    """A diagnostic of the pixel paradigm: one half of every decision from ``oracle_pixel``, the
    other from the trained VLM, to tell which half a learned policy fails at.

    ``oracle="region"``: the oracle's region decides (its directive is answered as it is); where
    it says forward, the VLM's pixel, decoded inside the RGB image (the region rule with no
    directive allowed; ``digits`` as for ``vlm``). ``oracle="pixel"``: the VLM's answer as it
    decodes it (``decode`` etc. as for ``vlm``), except that a forward pixel is replaced by the
    oracle's where the oracle also says forward. ``oracle="stop"``: the oracle's turns and forward
    pixels, and STOP only where the VLM says so (where the oracle alone would stop, the forward
    fallback pixel, as ``clock_oracle`` does): the VLM's STOP decision scored on its own, beside
    ``clock_oracle``'s. ``oracle="move"``, its complement: STOP where the oracle stops, and
    everywhere else the VLM's turn or forward pixel (the region rule with STOP never allowed): the
    VLM's turn half scored on its own. Every other parameter is ``vlm``'s."""

    name, own, deterministic = "half_oracle", "oracle", True

    @classmethod
    def _learned_params(cls, oracle, params: dict) -> dict:
        if oracle == "region":  # a directive only where its probability is 1: the pixel inside the image
            return {**params, "decode": "region", "stop_threshold": 1.0, "turn_threshold": 1.0}
        if oracle == "move":  # the region rule without its STOP: a turn or a forward pixel
            return {**params, "decode": "region", "stop_threshold": 1.0}
        return params

    @staticmethod
    def _check_own(oracle) -> None:
        if oracle not in ("region", "pixel", "stop", "move"):
            raise ValueError(f"policy.params.oracle={oracle!r}: choose region (the oracle's region, the VLM's "
                             f"forward pixel), pixel (the VLM's region, the oracle's forward pixel), stop (the "
                             f"oracle's turns and pixels, the VLM's STOP) or move (the VLM's turns and pixels, the "
                             f"oracle's STOP)")

    def __init__(self, paradigm: str, learned: "VLMPolicy", oracle: str, canvas: Canvas = Canvas()) -> None:
        super().__init__(paradigm, learned, canvas)
        self.oracle = oracle

    @staticmethod
    def answer_all(policies: list["HalfOracle"], views: list[View]) -> list[str]:
        learned = VLMPolicy.answer_all([p.learned for p in policies], views)
        return [p.combine(view, text) for p, view, text in zip(policies, views, learned)]

    def combine(self, view: View, learned: str) -> str:
        """The answer from the oracle's coordinate and the VLM's (a text of the pixel paradigm)."""
        gt, decision = self.gt.coord(view), parse_output(self.paradigm, learned)
        mine = decision.coord if decision.ok else None
        gt_forward = self.canvas.region_of(gt) == Region.RGB
        if self.oracle == "stop":  # the VLM's STOP alone; where the oracle alone would stop, walk on
            if mine is not None and self.canvas.region_of(mine) == Region.STOP:
                return render_pixel_answer(self.paradigm, view.round, mine, self.canvas)
            return render_pixel_answer(self.paradigm, view.round, walk_on(gt, self.canvas), self.canvas)
        if self.oracle == "move":  # the oracle's STOP alone
            return render_pixel_answer(self.paradigm, view.round, gt, self.canvas) \
                if self.canvas.region_of(gt) == Region.STOP else learned
        if self.oracle == "region":
            if not gt_forward:
                return render_pixel_answer(self.paradigm, view.round, gt, self.canvas)
            lo, hi = self.canvas.rgb_cells
            coord = FORWARD_FALLBACK if mine is None else tuple(int(x) for x in np.clip(mine, lo, hi))
            return render_pixel_answer(self.paradigm, view.round, coord, self.canvas)
        if mine is not None and gt_forward and self.canvas.region_of(mine) == Region.RGB:
            return render_pixel_answer(self.paradigm, view.round, gt, self.canvas)
        return learned


@POLICIES.register("dagger")
class DaggerMixture(_LearnedWithOracle):
    """DAgger's rollout policy (Ross et al. 2011; pixel paradigm): at each call ``oracle_pixel``'s
    answer with probability ``beta``, else the trained VLM's (every other parameter is ``vlm``'s);
    the draw is seeded by the episode id. Its evaluation of the train split is what
    :mod:`g2p.data.onpolicy` labels into on-policy corpus rows; a row trained on them is a
    deviation of the paper's data and says so."""

    name, own, deterministic = "dagger", "beta", False

    @staticmethod
    def _check_own(beta) -> None:
        if not isinstance(beta, (int, float)) or not 0 <= beta <= 1:
            raise ValueError(f"policy.params.beta={beta!r}: the probability of the oracle's answer at a call, "
                             f"in [0, 1]")

    def __init__(self, paradigm: str, learned: "VLMPolicy", beta: float, canvas: Canvas = Canvas()) -> None:
        super().__init__(paradigm, learned, canvas)
        self.beta, self.rng = float(beta), np.random.default_rng(0)

    def reset(self, episode: Episode, sim: Simulator) -> None:
        super().reset(episode, sim)
        self.rng = np.random.default_rng(_seed(self.name, episode))

    @staticmethod
    def answer_all(policies: list["DaggerMixture"], views: list[View]) -> list[str]:
        oracle = [p.rng.random() < p.beta for p in policies]
        out = [p.gt.answer(v) if o else "" for p, v, o in zip(policies, views, oracle)]
        mine = [i for i, o in enumerate(oracle) if not o]
        if mine:
            texts = VLMPolicy.answer_all([policies[i].learned for i in mine], [views[i] for i in mine])
            for i, text in zip(mine, texts):
                out[i] = text
        return out


def clock_stop_step(index: pd.DataFrame, success_distance: float = SUCCESS_DISTANCE_M) -> int:
    """The step count ``k`` at which a blind clock on the GT rollouts of a corpus index (columns
    ``episode_id``, ``step``, ``dist_to_goal``: the corpus's Euclidean distance) ends the most
    episodes within ``success_distance`` of the goal (the smallest such ``k`` on ties). A rollout
    shorter than ``k`` counts as a failure: a blind clock does not know it has arrived, and walks on."""
    if index.empty:
        raise ValueError("clock_stop_step: the corpus index has no rows to choose a stop step on")
    episode = index["episode_id"].astype("category").cat.codes.to_numpy()
    within = np.zeros((episode.max() + 1, int(index["step"].max()) + 1), dtype=bool)  # (episodes, step k)
    within[episode, index["step"].to_numpy()] = index["dist_to_goal"].to_numpy() < success_distance
    return int(np.argmax(within.mean(0)))


@POLICIES.register("clock_oracle")
class ClockOracle(OraclePixel):
    """A diagnostic of the STOP decision (pixel paradigm; docs/cpu_instrument.md sections 17-19):
    ``oracle_pixel``'s turns and forward pixels, but STOP only by a clock, at the first call after
    ``stop_at`` low-level actions; before that, where the oracle would stop, it walks on (the
    forward fallback pixel), as a clock that cannot tell it has arrived does. ``stop_at`` is chosen
    on the train corpus (``corpus``, :func:`clock_stop_step`) unless given. The benchmark's STOP is
    mostly progress along the walk: this row scores what a policy that reads progress as a step
    count, and gets every turn and pixel right, reaches."""

    name, paradigms = "clock_oracle", ("pixel",)
    deterministic = False  # its answer depends on the steps taken, not on the view alone

    @classmethod
    def from_config(cls, cfg, corpus: str, stop_at: int | None = None):
        return cls(cfg.paradigm.name, stop_at=cls.stop_step(corpus) if stop_at is None else stop_at)

    @classmethod
    def check(cls, corpus: str | None = None, stop_at: int | None = None) -> None:
        if stop_at is None:
            cls._index(corpus)  # exists (the step is chosen once, in from_config)
        elif stop_at < 1:
            raise ValueError(f"policy.params.stop_at={stop_at}: a number of low-level actions >= 1 (or null: chosen on "
                             "the train corpus)")

    @classmethod
    def stop_step(cls, corpus: str | None) -> int:
        return clock_stop_step(pd.read_parquet(cls._index(corpus), columns=["episode_id", "step", "dist_to_goal"]))

    @staticmethod
    def _index(corpus: str | None) -> Path:
        index = Path(str(corpus)) / "index.parquet"
        if not index.exists():
            raise FileNotFoundError(f"clock_oracle chooses its stop step on the train corpus, but {index} does not "
                                    "exist: build it with `python -m g2p.data` (or set policy.params.stop_at)")
        return index

    def __init__(self, paradigm: str, stop_at: int, canvas: Canvas = Canvas()) -> None:
        super().__init__(paradigm, canvas)
        self.stop_at = stop_at

    def coord(self, view: View) -> tuple[int, int]:
        if len(view.trajectory.positions) - 1 >= self.stop_at:
            return DIRECTIVE_COORDS[Region.STOP]
        return walk_on(super().coord(view), self.canvas)


def policy_class(cfg) -> type:
    """The class a :class:`g2p.config.PolicyConfig` names (``target``, else its ``name``)."""
    return POLICIES.get(cfg.target or cfg.name)


def build_policy(cfg):
    """The policy of an evaluation config: ``policy_class(cfg.policy).from_config(cfg, **cfg.policy.params)``."""
    cls = policy_class(cfg.policy)
    try:
        return cls.from_config(cfg, **cfg.policy.params)
    except TypeError as e:
        raise ValueError(f"bad parameters for policy {cfg.policy.name!r} (policy.params={dict(cfg.policy.params)}): "
                         f"{e}") from None


def make_policy(name: str, paradigm: str, **params):
    """A reference policy by registered name (the ones built from a paradigm alone)."""
    return POLICIES.build(name, paradigm, **params)
