"""The five output paradigms of Table 2 and their target strings.

=====================  ==========================================  =========================
paradigm               target string (one VLM call)                 from
=====================  ==========================================  =========================
``pixel``              ``XXX, YYY``                                 GT pixel (Sec. 3.2)
``one_action``         ``Forward`` / ``Left`` / ``Right`` / ``Stop``  next oracle action
``four_actions``       four of them, comma separated                next 4 oracle actions
``action_pixel_par``   ``Forward,XXX,YYY`` / ``Left`` / ... / ``Stop``  GT pixel and its region
``action_pixel_seq``   round 1 ``Select_Pixel`` / ``Left`` / ... ;  GT pixel and its region
                       round 2 ``XXX,YYY`` when Select_Pixel
=====================  ==========================================  =========================

The action-pixel forms take their action from the GT pixel's region (RGB -> Forward /
Select_Pixel with that pixel, LEFT/RIGHT -> Left/Right, STOP -> Stop), so every paradigm
that can name a pixel is supervised by the same decision as the Pixel paradigm.
"""
from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from g2p.canvas import Region, format_coordinate, parse_coordinate
from g2p.labels import Action

# name -> (interface: what it names, pixel or action; the corpus columns of its targets, one per round)
PARADIGMS = {
    "pixel": ("pixel", ("target_pixel",)),
    "one_action": ("action", ("target_one_action",)),
    "four_actions": ("action", ("target_four_actions",)),
    "action_pixel_par": ("pixel", ("target_action_pixel_par",)),
    "action_pixel_seq": ("pixel", ("target_action_pixel_seq_1", "target_action_pixel_seq_2")),
}
ACTION_PARADIGMS = tuple(p for p, (interface, _) in PARADIGMS.items() if interface == "action")
PIXEL_PARADIGMS = tuple(p for p, (interface, _) in PARADIGMS.items() if interface == "pixel")
ACTION_WORDS = {Action.STOP: "Stop", Action.MOVE_FORWARD: "Forward", Action.TURN_LEFT: "Left",
                Action.TURN_RIGHT: "Right"}
REGION_WORDS = {Region.RGB: "Forward", Region.LEFT: "Left", Region.RIGHT: "Right", Region.STOP: "Stop"}
SELECT_PIXEL = "Select_Pixel"


def pixel_answer(paradigm: str, round: int, region: Region, coord) -> str:
    """A canvas coordinate of ``region`` as the answer of a pixel-capable paradigm (the region
    decides the action-pixel words; action_pixel_seq round 2 is the bare pixel, empty when
    round 1 named no pixel)."""
    bare = f"{int(coord[0]):03d},{int(coord[1]):03d}"
    forward = region == Region.RGB
    if paradigm == "pixel":
        return format_coordinate(coord)
    if paradigm == "action_pixel_par":
        return f"Forward,{bare}" if forward else REGION_WORDS[Region(int(region))]
    if round == 2:
        return bare if forward else ""
    return SELECT_PIXEL if forward else REGION_WORDS[Region(int(region))]


def target_strings(region: np.ndarray, coord: np.ndarray, actions: np.ndarray) -> dict[str, list[str]]:
    """Per-step target strings of every paradigm (``action_pixel_seq`` gives two rounds).

    ``region (T,)`` and ``coord (T, 2)`` are the pixel targets, ``actions (T, 4)`` the next
    four oracle actions (:func:`g2p.labels.action_targets`).
    """
    region, coord, actions = np.asarray(region), np.asarray(coord), np.asarray(actions)
    if actions.ndim != 2 or actions.shape[1] < 4 or len(actions) != len(region) or coord.shape != (len(region), 2):
        raise ValueError(f"need region (T,), coord (T, 2) and actions (T, 4); got {region.shape}, {coord.shape}, "
                         f"{actions.shape}")
    def pixels(paradigm: str, round: int = 1) -> list[str]:
        return [pixel_answer(paradigm, round, Region(int(r)), c) for r, c in zip(region, coord)]

    return {
        "pixel": pixels("pixel"),
        "one_action": [ACTION_WORDS[Action(int(a))] for a in actions[:, 0]],
        "four_actions": [",".join(ACTION_WORDS[Action(int(a))] for a in row[:4]) for row in actions],
        "action_pixel_par": pixels("action_pixel_par"),
        "action_pixel_seq_1": pixels("action_pixel_seq"),
        "action_pixel_seq_2": pixels("action_pixel_seq", 2),
    }


# --- reading a model's answer ------------------------------------------------------------------
WORD_ACTIONS = {w.lower(): a for a, w in ACTION_WORDS.items()}
DIGIT = "0"
"""In :func:`output_forms`, each ``0`` stands for any digit (constrained decoding's wildcard)."""


@dataclass(frozen=True)
class Decision:
    """What one answer means. Exactly one of ``coord`` (a canvas coordinate 000-999, whose region
    the executor resolves), ``actions`` or ``select_pixel`` is set, unless ``failure`` names why
    the text did not parse (``"empty"`` or ``"malformed"``); the caller counts failures and falls
    back (never raised, so an episode always completes)."""

    coord: tuple[int, int] | None = None
    actions: tuple[Action, ...] = ()
    select_pixel: bool = False
    failure: str | None = None

    @property
    def ok(self) -> bool:
        return self.failure is None


def parse_output(paradigm: str, text: str, round: int = 1) -> Decision:
    """Parse a model answer of ``paradigm`` (``round=2``: action_pixel_seq's pixel round)."""
    _check_paradigm(paradigm, round)
    if not isinstance(text, str) or not text.strip():
        return Decision(failure="empty")
    t = text.strip()
    if paradigm == "pixel" or (paradigm == "action_pixel_seq" and round == 2):
        return _coord(t)
    words = [w.strip() for w in t.split(",")]
    if paradigm == "one_action" or paradigm == "four_actions":
        acts = tuple(WORD_ACTIONS.get(w.lower()) for w in words)
        if len(acts) != (1 if paradigm == "one_action" else 4) or None in acts:
            return Decision(failure="malformed")
        return Decision(actions=acts)
    head = words[0].lower()
    if paradigm == "action_pixel_par" and head == "forward":
        return _coord(t.split(",", 1)[1]) if len(words) == 3 else Decision(failure="malformed")
    if paradigm == "action_pixel_seq" and head == SELECT_PIXEL.lower() and len(words) == 1:
        return Decision(select_pixel=True)
    act = WORD_ACTIONS.get(head)
    if len(words) != 1 or act is None or act == Action.MOVE_FORWARD:
        return Decision(failure="malformed")
    return Decision(actions=(act,))


def _coord(text: str) -> Decision:
    try:
        return Decision(coord=parse_coordinate(text))
    except ValueError:
        return Decision(failure="malformed")


def output_forms(paradigm: str, round: int = 1) -> list[str]:
    """Every answer shape of ``paradigm`` with each digit written ``0`` (:data:`DIGIT`): the
    language that constrained decoding (:mod:`g2p.model.decode`) keeps the model inside."""
    _check_paradigm(paradigm, round)
    words = [ACTION_WORDS[a] for a in (Action.MOVE_FORWARD, Action.TURN_LEFT, Action.TURN_RIGHT, Action.STOP)]
    if paradigm == "pixel":
        return ["000, 000"]
    if paradigm == "one_action":
        return words
    if paradigm == "four_actions":
        return [",".join(c) for c in itertools.product(words, repeat=4)]
    if paradigm == "action_pixel_par":
        return ["Forward,000,000"] + words[1:]
    return [SELECT_PIXEL] + words[1:] if round == 1 else ["000,000"]


def target_columns(paradigm: str) -> tuple[str, ...]:
    """The corpus columns holding ``paradigm``'s target strings (:func:`target_strings`), one per round."""
    _check_paradigm(paradigm, 1)
    return PARADIGMS[paradigm][1]


def _check_paradigm(paradigm: str, round: int) -> None:
    if paradigm not in PARADIGMS:
        raise ValueError(f"unknown paradigm {paradigm!r}; choose one of {', '.join(PARADIGMS)}")
    if round not in ((1, 2) if paradigm == "action_pixel_seq" else (1,)):
        raise ValueError(f"paradigm {paradigm!r} has no round {round}")
