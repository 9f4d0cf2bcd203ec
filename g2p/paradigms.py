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

import numpy as np

from g2p.canvas import Region, format_coordinate
from g2p.labels import Action

PARADIGMS = ("pixel", "one_action", "four_actions", "action_pixel_par", "action_pixel_seq")
ACTION_WORDS = {Action.STOP: "Stop", Action.MOVE_FORWARD: "Forward", Action.TURN_LEFT: "Left",
                Action.TURN_RIGHT: "Right"}
REGION_WORDS = {Region.RGB: "Forward", Region.LEFT: "Left", Region.RIGHT: "Right", Region.STOP: "Stop"}
SELECT_PIXEL = "Select_Pixel"


def target_strings(region: np.ndarray, coord: np.ndarray, actions: np.ndarray) -> dict[str, list[str]]:
    """Per-step target strings of every paradigm (``action_pixel_seq`` gives two rounds).

    ``region (T,)`` and ``coord (T, 2)`` are the pixel targets, ``actions (T, 4)`` the next
    four oracle actions (:func:`g2p.labels.action_targets`).
    """
    region, coord, actions = np.asarray(region), np.asarray(coord), np.asarray(actions)
    if actions.ndim != 2 or actions.shape[1] < 4 or len(actions) != len(region) or coord.shape != (len(region), 2):
        raise ValueError(f"need region (T,), coord (T, 2) and actions (T, 4); got {region.shape}, {coord.shape}, "
                         f"{actions.shape}")
    rgb = region == Region.RGB
    pixel = [format_coordinate(c) for c in coord]
    bare = [f"{int(u):03d},{int(v):03d}" for u, v in coord]
    word = [REGION_WORDS[Region(int(r))] for r in region]
    return {
        "pixel": pixel,
        "one_action": [ACTION_WORDS[Action(int(a))] for a in actions[:, 0]],
        "four_actions": [",".join(ACTION_WORDS[Action(int(a))] for a in row[:4]) for row in actions],
        "action_pixel_par": [f"Forward,{b}" if f else w for f, b, w in zip(rgb, bare, word)],
        "action_pixel_seq_1": [SELECT_PIXEL if f else w for f, w in zip(rgb, word)],
        "action_pixel_seq_2": [b if f else "" for f, b in zip(rgb, bare)],
    }
