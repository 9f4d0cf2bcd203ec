"""The execution pipeline: a model answer -> low-level actions (Sec. 3.3, App. C).

One *decision* asks the policy for an answer in the paradigm's language (two calls for
action_pixel_seq when round 1 says ``Select_Pixel``), parses it (:func:`parse_output`) and
executes it:

* a canvas coordinate in the RGB region -> :func:`waypoint_from_pixel` (depth back-projection,
  snapped to the navigable floor) -> the shortest-path follower tracks it for at most
  ``horizon`` low-level actions (``None`` = until reached);
* a coordinate in the LEFT / RIGHT pad -> ``turn_actions`` turns; in the bottom pad -> STOP;
* action words (one_action, four_actions, action-pixel directives) -> those actions in order.

The episode ends at STOP or after ``max_steps`` low-level actions (then unsuccessful).

Fallbacks, each counted in the result and never raised:

* ``oscillation`` (App. C): when the last ``oscillation_window`` (20) low-level actions are all
  turns that switch direction at least ``oscillation_switches`` (5) times, the decision's answer
  is overridden by the forward pixel (500, 970). A policy turning one way never triggers it
  unless ``oscillation_switches`` is 0 (any ``oscillation_window`` turns in a row).
  An evaluation sets both (:class:`OscillationConfig`; keyed only when not App. C's).
* ``parse``: an answer that does not parse executes the forward fallback as well (the
  pixel (500, 970), or one MOVE_FORWARD for the action paradigms); its failure kind is counted.
* ``depth``: no valid depth around the pixel -> the first valid depth along the image segment
  from the pixel to the bottom centre (``depth_hole``), none at all -> the pixel is ignored.
* ``unreachable`` (the follower cannot reach the snapped waypoint) and ``no_motion`` (it is
  already within ``waypoint_radius``): no action is executed; every decision counts against
  ``max_steps`` as well, so an episode always ends. With ``blocked="turn"`` (not the paper's; a
  research option, docs/cpu_instrument.md section 26) such a forward pixel turns the agent once
  instead, towards the half of its depth frame that is more open (counted as ``blocked_turn``): a
  model that answers "forward" at a wall otherwise asks the same view until ``max_steps``.

A decision that executes no action leaves the next call's view exactly as this one's (the
pose, the frames, the history). A policy that says it is ``deterministic`` (the same view, the
same answer: the oracles, ``forward_only``, the greedy or region-decoded VLM) would then give
the same answer until ``max_steps`` decisions: the rest of such an episode is written as those
repeats without asking (:func:`_repeat`; ``EpisodeResult.repeated`` counts the calls so
answered), and its record is the one the loop would have made, timings aside.

An episode is a coroutine (:func:`episode_steps`): it yields each policy call's
:class:`View` and is sent the answer. :func:`run_episode` answers one call at a time;
:func:`run_episodes` runs several episodes in lock-step and answers each tick's calls
together (:func:`answer_views`: a policy's ``answer_all`` batches them), which changes no
episode's course.

Call kinds: ``forward`` (an answer that named a forward pixel: the paper's pixel-selection
count), ``directive`` (turn/stop through a pad or a word, in a pixel-capable paradigm),
``action`` (one_action / four_actions answers), ``select`` (action_pixel_seq's round 1
``Select_Pixel``), ``failed`` (unparsable). ``calls`` is their sum: every model call.
"""
from __future__ import annotations

import copy
import time
from collections import Counter
from collections.abc import Callable, Generator, Iterable, Iterator
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from g2p.canvas import FORWARD_FALLBACK, Canvas, Region
from g2p.data.episodes import Episode
from g2p.geometry import Camera, back_project, camera_to_world
from g2p.labels import Action
from g2p.memo import array_key
from g2p.paradigms import ACTION_PARADIGMS, PARADIGMS, Decision, parse_output
from g2p.sim.protocol import Obs, Simulator
from g2p.track import Track


BLOCKED = ("none", "turn")  # AgentConfig.blocked


@dataclass
class OscillationConfig:
    """App. C's oscillation fallback (:func:`oscillating`), as an evaluation sets it
    (``oscillation.window``, ``oscillation.switches``): when the last ``window`` low-level actions
    are all turns that switch direction at least ``switches`` times, the decision's answer is
    overridden by the forward pixel (500, 970). The paper's constants are the defaults;
    ``window=2 switches=1`` (a research setting, docs/cpu_instrument.md section 31) goes forward at
    the decision after the first reversal; ``window=24 switches=0`` (section 34) after a full circle
    of 15-degree turns in place, whichever way."""

    window: int = 20
    switches: int = 5


@dataclass(frozen=True)
class AgentConfig:
    paradigm: str = "pixel"
    horizon: int | None = 5  # App. C: t = 5; None = until the waypoint is reached
    max_steps: int = 500
    turn_actions: int = 1
    waypoint_radius: float = 0.25
    depth_window: int = 2  # median over a (2w+1)^2 window
    oscillation_window: int = OscillationConfig.window  # App. C's constants, kept in one place
    oscillation_switches: int = OscillationConfig.switches
    canvas: Canvas = field(default_factory=Canvas)
    blocked: str = "none"  # none (the paper's) | turn: a forward pixel that moves nothing turns towards open space

    def __post_init__(self) -> None:
        if self.paradigm not in PARADIGMS:
            raise ValueError(f"unknown paradigm {self.paradigm!r}; choose one of {', '.join(PARADIGMS)}")
        if self.horizon is not None and (int(self.horizon) != self.horizon or self.horizon < 1):
            raise ValueError(f"horizon must be a positive integer or None (unlimited), got {self.horizon!r}")
        if self.max_steps < 1 or self.turn_actions < 1:
            raise ValueError(f"max_steps ({self.max_steps}) and turn_actions ({self.turn_actions}) must be >= 1")
        if not 0 <= self.oscillation_switches < self.oscillation_window:
            raise ValueError(f"oscillation.switches={self.oscillation_switches} must be >= 0 and below "
                             f"oscillation.window={self.oscillation_window} (a window of w actions switches at most "
                             f"w - 1 times; App. C's: window 20, switches 5; switches 0: any w turns in a row)")
        if self.blocked not in BLOCKED:
            raise ValueError(f"blocked={self.blocked!r}: choose one of {', '.join(BLOCKED)}")


class Trajectory:
    """What the agent has executed so far: one pose and frame per low-level step (the
    history strategies and the overlay read it exactly as they read a corpus episode)."""

    def __init__(self, camera: Camera, obs: Obs, keep_frames: bool) -> None:
        self.camera, self.keep_frames = camera, keep_frames
        self.positions, self.headings = [obs.position], [obs.heading]
        self.rgb = [obs.rgb] if keep_frames else []
        self._depths = [obs.depth] if keep_frames else []  # the steps' depth frames not yet in the track
        self._track: Track | None = None
        self._keys: dict[int, bytes] = {}  # content digests of the frames asked for so far

    def add(self, obs: Obs) -> None:
        self.positions.append(obs.position)
        self.headings.append(obs.heading)
        if self.keep_frames:
            self.rgb.append(obs.rgb)
            self._depths.append(obs.depth)

    def frame_key(self, k: int) -> bytes:
        """A content digest of frame ``k`` (:func:`g2p.memo.array_key`), computed once: the history
        frames an agent shows come back decision after decision."""
        if k not in self._keys:
            self._keys[k] = array_key(self.rgb[k])
        return self._keys[k]

    def track(self) -> Track:
        """The executed trajectory as a :class:`Track`, grown incrementally (it keeps the depth frames)."""
        if not self.keep_frames:
            raise RuntimeError("this trajectory keeps no frames; the policy must declare needs_frames = True")
        if self._track is None:
            self._track = Track(self.camera, np.stack(self.positions), np.asarray(self.headings), np.stack(self._depths))
        else:
            for i, depth in enumerate(self._depths, start=len(self._track)):
                self._track.append(self.positions[i], self.headings[i], depth)
        self._depths = []
        return self._track


@dataclass
class View:
    """What a policy is shown for one call."""

    episode: Episode
    obs: Obs
    trajectory: Trajectory
    paradigm: str
    round: int = 1
    answers: tuple[str, ...] = ()  # earlier rounds of this decision


class Policy(Protocol):
    """What the agent asks. Optional: ``answer_all(policies, views)`` (a classmethod-like
    batched answer, one view per concurrent episode, each with its episode's instance) and
    ``fork()`` (an instance for another concurrent episode), see :func:`run_episodes`."""

    name: str
    needs_frames: bool  # keep every frame of the executed trajectory (history images)
    # optional, default False: the same view always gets the same answer (no rng, no state
    # carried from call to call); an episode stuck on one view is then completed without asking
    deterministic: bool

    def reset(self, episode: Episode, sim: Simulator) -> None: ...

    def answer(self, view: View) -> str: ...


@dataclass
class EpisodeResult:
    episode_id: str
    positions: np.ndarray  # (steps + 1, 3): start, then after every low-level action
    headings: list[float]  # (steps + 1,) likewise
    actions: list[int]
    called_stop: bool
    calls: Counter = field(default_factory=Counter)
    failures: Counter = field(default_factory=Counter)
    fallbacks: Counter = field(default_factory=Counter)
    answers: list[tuple[int, str]] = field(default_factory=list)  # (step, answer) per call
    policy_s: float = 0.0
    sim_s: float = 0.0
    wall_s: float = 0.0
    decisions: int = 0
    repeated: int = 0  # calls answered by repeating the last one (see _repeat), included in calls

    @property
    def steps(self) -> int:
        return len(self.actions)


class _TimedSim:
    """Forwards to the simulator and adds the time spent there to ``seconds``, and that of
    rendering the observations it returns whenever they are read."""

    def __init__(self, sim: Simulator) -> None:
        self._sim, self.seconds = sim, 0.0

    def __getattr__(self, name):
        target = getattr(self._sim, name)
        if not callable(target):
            return target

        def timed(*args, **kwargs):
            t = time.perf_counter()
            try:
                out = target(*args, **kwargs)
            finally:
                self.seconds += time.perf_counter() - t
            return out.timed(self) if isinstance(out, Obs) else out
        return timed


def waypoint_from_pixel(coord: tuple[int, int], obs: Obs, camera: Camera, canvas: Canvas,
                        window: int = 2) -> tuple[np.ndarray | None, str | None]:
    """Back-project a canvas coordinate in the RGB region with the depth there (median of the
    valid depths in a ``(2 window + 1)^2`` window; a hole -> the first valid depth on the image
    segment towards the bottom centre). Returns ``(world point, fallback or None)``."""
    uv = np.clip(canvas.normalized_to_rgb(np.asarray(coord)), [0.0, 0.0], [camera.width - 1e-6, camera.height - 1e-6])
    d, fallback = _depth_at(obs.depth, uv, window), None
    if d is None:
        fallback = "depth_hole"
        bottom = np.array([camera.width / 2, camera.height - 0.5])
        for a in np.linspace(0.0, 1.0, 64)[1:]:
            p = uv + a * (bottom - uv)
            if (d := _depth_at(obs.depth, p, 0)) is not None:
                uv = p
                break
        else:
            return None, "no_depth"
    cam = back_project(uv[None, None], np.array([[d]]), camera)
    return camera_to_world(cam, obs.position[None], np.array([obs.heading]), camera)[0, 0], fallback


def _depth_at(depth: np.ndarray, uv: np.ndarray, w: int) -> float | None:
    r, c = int(uv[1]), int(uv[0])
    patch = depth[max(r - w, 0):r + w + 1, max(c - w, 0):c + w + 1]
    valid = patch[patch > 0]
    return float(np.median(valid)) if valid.size else None


def oscillating(actions: list[int], window: int, switches: int) -> bool:
    """The last ``window`` actions are all turns with at least ``switches`` direction changes."""
    if len(actions) < window:
        return False
    tail = np.asarray(actions[-window:])
    if not np.all((tail == Action.TURN_LEFT) | (tail == Action.TURN_RIGHT)):
        return False
    return int(np.sum(tail[1:] != tail[:-1])) >= switches


def episode_steps(sim: Simulator, episode: Episode, policy: Policy,
                  cfg: AgentConfig) -> Generator[View, tuple[str, float], EpisodeResult]:
    """One episode as a coroutine: it yields the :class:`View` of each policy call and is sent
    ``(answer, seconds the answer took)``; it returns the :class:`EpisodeResult`. Whoever asks
    the policy (:func:`run_episode` one call at a time, :func:`run_episodes` many episodes in
    one batched call) the episode executes exactly the same; it never raises for an answer."""
    t_start = time.perf_counter()
    tsim = _TimedSim(sim)
    policy.reset(episode, tsim)
    obs = tsim.reset(episode.start_position, episode.start_heading)
    traj = Trajectory(sim.config.camera, obs, policy.needs_frames)
    res = EpisodeResult(episode.episode_id, np.empty((0, 3)), [], [], False)

    active, since, answering = 0.0, t_start, 0.0  # wall_s: this episode's own time, not its batch's

    def ask(round_: int, answers: tuple[str, ...]) -> Generator[View, tuple[str, float], str]:
        """One policy call. Simulator queries of privileged policies while answering count as
        simulator time; the time other episodes of a batch take is nobody's here."""
        nonlocal active, since, answering
        s0, active = tsim.seconds, active + time.perf_counter() - since
        text, seconds = yield View(episode, obs, traj, cfg.paradigm, round_, answers)
        since, answering = time.perf_counter(), answering + seconds
        res.policy_s += max(seconds - (tsim.seconds - s0), 0.0)
        return text

    def execute(action: Action) -> bool:
        """One low-level action; True when the episode is over."""
        nonlocal obs
        if action == Action.STOP:
            res.called_stop = True
            return True
        obs = tsim.step(action)
        res.actions.append(int(action))
        traj.add(obs)
        return res.steps >= cfg.max_steps

    def follow(coord: tuple[int, int]) -> bool:
        region = cfg.canvas.region_of(coord)
        if region == Region.STOP:
            return execute(Action.STOP)
        if region != Region.RGB:
            turn = Action.TURN_LEFT if region == Region.LEFT else Action.TURN_RIGHT
            return any(execute(turn) for _ in range(cfg.turn_actions))
        target, fallback = waypoint_from_pixel(coord, obs, sim.config.camera, cfg.canvas, cfg.depth_window)
        if fallback:
            res.fallbacks[fallback] += 1
        if target is None:
            return blocked()
        target = tsim.snap_point(target)
        for n in range(cfg.horizon or cfg.max_steps):
            step = tsim.next_action(target, cfg.waypoint_radius)
            if step.reason != "moving":
                if n == 0:
                    res.fallbacks["unreachable" if step.reason == "unreachable" else "no_motion"] += 1
                    return blocked()
                return False
            if execute(step.action):
                return True
        return False

    def blocked() -> bool:  # a forward pixel that executed nothing: the view stays, unless blocked="turn"
        if cfg.blocked == "none":
            return False
        res.fallbacks["blocked_turn"] += 1
        return execute(open_side(obs.depth))

    def run(decision: Decision) -> bool:
        if decision.coord is not None:
            return follow(decision.coord)
        for a in decision.actions:
            if execute(a):
                return True
        return False

    done, since_override = False, 0
    deterministic = bool(getattr(policy, "deterministic", False))
    while not done and res.decisions < cfg.max_steps:
        if deterministic:  # what this decision adds, in case it executes nothing (_repeat)
            state = (res.steps, since_override)
            mark = (len(res.answers), Counter(res.calls), Counter(res.failures), Counter(res.fallbacks))
        res.decisions += 1
        text = yield from ask(1, ())
        res.answers.append((res.steps, text))
        decision = parse_output(cfg.paradigm, text)
        if decision.select_pixel:
            res.calls["select"] += 1
            text2 = yield from ask(2, (text,))
            res.answers.append((res.steps, text2))
            decision = parse_output(cfg.paradigm, text2, round=2)
        res.calls[_kind(decision, cfg)] += 1
        if not decision.ok:
            res.failures[decision.failure] += 1
            res.fallbacks["parse"] += 1
            decision = _forward_fallback(cfg)
        if oscillating(res.actions[since_override:], cfg.oscillation_window, cfg.oscillation_switches):
            res.fallbacks["oscillation"] += 1
            decision = Decision(coord=FORWARD_FALLBACK)
            since_override = res.steps  # a new window must fill before the next override
        done = run(decision)
        if not done and deterministic and (res.steps, since_override) == state:
            _repeat(res, mark, cfg.max_steps - res.decisions)
    res.positions, res.headings = np.stack(traj.positions), [float(h) for h in traj.headings]
    res.sim_s = tsim.seconds
    res.wall_s = active + time.perf_counter() - since + answering
    return res


def open_side(depth: np.ndarray) -> Action:
    """The turn towards the more open half of a depth frame (the larger median depth; invalid
    depth, 0 or non-finite, ignored; a tie or no valid depth turns left)."""
    d = np.where(np.isfinite(depth) & (depth > 0), depth, np.nan).reshape(depth.shape[0], depth.shape[1], -1)
    half = d.shape[1] // 2
    left, right = (float(np.nanmedian(h)) if np.isfinite(h).any() else 0.0 for h in (d[:, :half], d[:, half:]))
    return Action.TURN_RIGHT if right > left else Action.TURN_LEFT


def _repeat(res: EpisodeResult, mark: tuple, k: int) -> None:
    """``k`` more of the decision just made, as the loop would have made them: its answers
    and its counts (calls, failures, fallbacks) again ``k`` times. For a deterministic policy
    whose decision executed nothing: the next view is this one, so is every later one."""
    answers, calls, failures, fallbacks = mark
    again = res.answers[answers:]
    res.answers.extend(again * k)
    for now, before in ((res.calls, calls), (res.failures, failures), (res.fallbacks, fallbacks)):
        for key, n in (now - before).items():
            now[key] += k * n
    res.repeated += k * len(again)
    res.decisions += k


def run_episode(sim: Simulator, episode: Episode, policy: Policy, cfg: AgentConfig) -> EpisodeResult:
    """Navigate one episode with ``policy``, one call at a time; never raises for anything the policy answers."""
    steps = episode_steps(sim, episode, policy, cfg)
    try:
        view = next(steps)
        while True:
            t = time.perf_counter()
            text = policy.answer(view)
            view = steps.send((text, time.perf_counter() - t))
    except StopIteration as stop:
        return stop.value


def answer_views(policies: list[Policy], views: list[View]) -> list[tuple[str, float]]:
    """Each view's answer from its episode's policy, with the seconds it took: one batched call
    where the policy class has ``answer_all(policies, views)`` (the time split evenly), else one
    ``answer`` per view."""
    batched = getattr(type(policies[0]), "answer_all", None)
    if batched is not None:
        t = time.perf_counter()
        texts = batched(policies, views)
        share = (time.perf_counter() - t) / len(views)
        return [(text, share) for text in texts]
    out = []
    for policy, view in zip(policies, views):
        t = time.perf_counter()
        out.append((policy.answer(view), time.perf_counter() - t))
    return out


def fork(policy: Policy) -> Policy:
    """Another instance of ``policy`` for a concurrent episode (``policy.fork()`` where it shares
    something heavy, a model say; else a deep copy: per-episode state must not be shared)."""
    return policy.fork() if hasattr(policy, "fork") else copy.deepcopy(policy)


def run_episodes(episodes: Iterable[Episode], slots: list[tuple[Callable[[Episode], Simulator], Policy]],
                 cfg: AgentConfig) -> Iterator[tuple[int, Episode, Simulator, EpisodeResult]]:
    """Navigate ``episodes`` in lock-step, one per slot (``(simulator for an episode, policy)``,
    neither shared between slots): at each tick every running episode's pending call goes to
    :func:`answer_views` together, and a slot whose episode ends takes the next one. Yields
    ``(slot, episode, its simulator, result)`` as episodes end; each result is the one
    :func:`run_episode` gives (the episode does not see the batch)."""
    queue, running = iter(episodes), {}

    def start(slot: int) -> Iterator[tuple[int, Episode, Simulator, EpisodeResult]]:
        for e in queue:
            sim = slots[slot][0](e)
            steps = episode_steps(sim, e, slots[slot][1], cfg)
            try:
                running[slot] = (e, sim, steps, next(steps))
                return
            except StopIteration as stop:  # an episode that asks nothing
                yield slot, e, sim, stop.value

    for slot in range(len(slots)):
        yield from start(slot)
    while running:
        order = sorted(running)
        answers = answer_views([slots[k][1] for k in order], [running[k][3] for k in order])
        for k, answer in zip(order, answers):
            e, sim, steps, _ = running[k]
            try:
                running[k] = (e, sim, steps, steps.send(answer))
            except StopIteration as stop:
                del running[k]
                yield k, e, sim, stop.value  # the caller reads the slot policy's episode_stats before it is reset
                yield from start(k)


def _kind(decision: Decision, cfg: AgentConfig) -> str:
    if not decision.ok:
        return "failed"
    if cfg.paradigm in ACTION_PARADIGMS:
        return "action"
    if decision.coord is not None and cfg.canvas.region_of(decision.coord) == Region.RGB:
        return "forward"
    return "directive"


def _forward_fallback(cfg: AgentConfig) -> Decision:
    if cfg.paradigm in ACTION_PARADIGMS:
        return Decision(actions=(Action.MOVE_FORWARD,))
    return Decision(coord=FORWARD_FALLBACK)
