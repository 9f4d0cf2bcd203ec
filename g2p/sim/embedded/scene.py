"""Procedural indoor scenes for the embedded simulator (stand-in for MP3D, App. C).

A scene is a grid of rooms (``rows x cols``), each with a type (bedroom, kitchen, ...),
joined by doors along a random spanning tree plus a few extra doors, and furnished with
landmarks (category + colour + height) against the walls. It is stored as cell grids at
``cell`` metres resolution:

* ``labels (Nz, Nx) int16``: ``FLOOR`` (0), ``WALL`` (1), or ``LANDMARK + i`` for landmark i;
* ``room (Nz, Nx) int16``: the room index of each cell (-1 outside every room).

World coordinates: cell ``(iz, ix)`` covers ``x in [ix*cell, (ix+1)*cell)``, ``z`` likewise,
floor at y = 0. ``Scene.save`` / ``Scene.load`` round-trip exactly (npz + JSON metadata).
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from g2p.store import atomic_write

FLOOR, WALL, LANDMARK = 0, 1, 2

ROOM_TYPES = {
    # type: (wall rgb, floor rgb, landmark categories)
    "bedroom": ((205, 180, 160), (150, 110, 80), ("bed", "wardrobe", "lamp", "dresser")),
    "kitchen": ((230, 230, 215), (180, 180, 190), ("fridge", "counter", "stove", "table")),
    "living room": ((190, 200, 170), (130, 90, 60), ("sofa", "tv stand", "armchair", "plant")),
    "bathroom": ((170, 210, 220), (220, 220, 225), ("bathtub", "sink", "toilet", "cabinet")),
    "office": ((200, 200, 200), (90, 90, 110), ("desk", "bookshelf", "chair", "printer")),
    "dining room": ((215, 190, 140), (120, 80, 50), ("dining table", "cupboard", "plant", "chair")),
    "hallway": ((225, 215, 200), (160, 150, 140), ("bench", "plant", "coat rack", "shoe rack")),
}
COLOURS = {
    "red": (200, 40, 40),
    "green": (40, 160, 60),
    "blue": (40, 70, 200),
    "yellow": (230, 200, 40),
    "white": (245, 245, 245),
    "black": (30, 30, 30),
    "orange": (240, 130, 30),
    "purple": (130, 50, 160),
}
LANDMARK_HEIGHT = {"bed": 0.6, "wardrobe": 2.0, "lamp": 1.5, "dresser": 1.0, "fridge": 1.8, "counter": 0.9,
                   "stove": 0.9, "table": 0.75, "sofa": 0.8, "tv stand": 0.6, "armchair": 0.9, "plant": 1.2,
                   "bathtub": 0.6, "sink": 0.9, "toilet": 0.8, "cabinet": 1.2, "desk": 0.75, "bookshelf": 1.9,
                   "chair": 0.9, "printer": 1.0, "dining table": 0.75, "cupboard": 1.9, "bench": 0.5,
                   "coat rack": 1.7, "shoe rack": 0.6}
WALL_HEIGHT = 2.5
CEILING_RGB = (235, 235, 235)


@dataclass(frozen=True)
class Room:
    type: str
    x0: float
    z0: float
    x1: float
    z1: float


@dataclass(frozen=True)
class Landmark:
    category: str
    colour: str
    height: float
    room: int
    x0: float
    z0: float
    x1: float
    z1: float


@dataclass
class Scene:
    scene_id: str
    cell: float
    labels: np.ndarray
    room: np.ndarray
    rooms: list[Room] = field(default_factory=list)
    landmarks: list[Landmark] = field(default_factory=list)

    @property
    def shape(self) -> tuple[int, int]:
        return self.labels.shape

    def cell_of(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(iz, ix)`` of world points ``(..., 3)`` (may lie outside the grid)."""
        p = np.asarray(points, dtype=np.float64)
        return np.floor(p[..., 2] / self.cell).astype(np.int64), np.floor(p[..., 0] / self.cell).astype(np.int64)

    def colour_tables(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Renderer inputs: room wall / floor rgb ``(R, 3)``, landmark rgb ``(L, 3)``, heights ``(L,)``."""
        walls = np.array([ROOM_TYPES[r.type][0] for r in self.rooms], dtype=np.float32).reshape(-1, 3)
        floors = np.array([ROOM_TYPES[r.type][1] for r in self.rooms], dtype=np.float32).reshape(-1, 3)
        marks = np.array([COLOURS[m.colour] for m in self.landmarks], dtype=np.float32).reshape(-1, 3)
        heights = np.array([m.height for m in self.landmarks], dtype=np.float64)
        return walls, floors, marks, heights

    def save(self, path: str | Path) -> None:
        meta = {
            "scene_id": self.scene_id,
            "cell": self.cell,
            "rooms": [r.__dict__ for r in self.rooms],
            "landmarks": [m.__dict__ for m in self.landmarks],
        }
        atomic_write(path, lambda p: np.savez_compressed(p, labels=self.labels, room=self.room,
                                                         meta=np.array(json.dumps(meta, sort_keys=True))))

    @classmethod
    def load(cls, path: str | Path) -> "Scene":
        try:
            with np.load(path) as z:
                meta = json.loads(str(z["meta"]))
                labels, room = z["labels"], z["room"]
        except (OSError, KeyError, ValueError) as e:
            raise ValueError(f"scene file {path} is not a g2p scene (.npz with labels, room, meta): {e}") from None
        return cls(
            scene_id=meta["scene_id"],
            cell=float(meta["cell"]),
            labels=labels,
            room=room,
            rooms=[Room(**r) for r in meta["rooms"]],
            landmarks=[Landmark(**m) for m in meta["landmarks"]],
        )


def generate_scene(
    seed: int,
    rows: int = 2,
    cols: int = 3,
    room_size: tuple[float, float] = (3.5, 6.0),
    cell: float = 0.1,
    door_width: float = 1.0,
    landmarks_per_room: tuple[int, int] = (1, 3),
) -> Scene:
    """A connected ``rows x cols`` floorplan from ``seed`` (same seed -> identical scene)."""
    if rows < 1 or cols < 1 or rows * cols < 2:
        raise ValueError(f"a scene needs at least two rooms, got rows={rows} cols={cols}")
    rng = np.random.default_rng(seed)
    wall = 2  # wall thickness in cells (0.2 m)
    widths = np.rint(rng.uniform(*room_size, cols) / cell).astype(int)
    depths = np.rint(rng.uniform(*room_size, rows) / cell).astype(int)
    xs = np.concatenate([[0], np.cumsum(widths + wall)])  # left wall of each column
    zs = np.concatenate([[0], np.cumsum(depths + wall)])
    nx, nz = xs[-1] + wall, zs[-1] + wall
    labels = np.full((nz, nx), WALL, dtype=np.int16)
    room = np.full((nz, nx), -1, dtype=np.int16)
    types = list(ROOM_TYPES)
    rooms: list[Room] = []
    for r in range(rows):
        for c in range(cols):
            k = len(rooms)
            x0, z0 = xs[c] + wall, zs[r] + wall
            labels[z0 : z0 + depths[r], x0 : x0 + widths[c]] = FLOOR
            room[z0 : z0 + depths[r], x0 : x0 + widths[c]] = k
            rooms.append(Room(types[int(rng.integers(len(types)))], x0 * cell, z0 * cell,
                              (x0 + widths[c]) * cell, (z0 + depths[r]) * cell))

    # doors: a random spanning tree over the room grid, plus one extra door
    edges = [((r, c), (r, c + 1)) for r in range(rows) for c in range(cols - 1)]
    edges += [((r, c), (r + 1, c)) for r in range(rows - 1) for c in range(cols)]
    order = rng.permutation(len(edges))
    parent = list(range(rows * cols))

    def find(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    doors, extra = [], []
    for e in order:
        (ra, ca), (rb, cb) = edges[e]
        a, b = find(ra * cols + ca), find(rb * cols + cb)
        (doors if a != b else extra).append(edges[e])
        parent[a] = b
    doors += extra[:1]
    half = int(round(door_width / cell / 2))
    door_cells = np.zeros_like(labels, dtype=bool)
    for (ra, ca), (rb, cb) in doors:
        if ra == rb:  # vertical wall between columns ca and cb
            x = xs[cb]
            lo, hi = zs[ra] + wall + half + 2, zs[ra] + wall + depths[ra] - half - 2
            zc = int(rng.integers(lo, hi + 1))
            labels[zc - half : zc + half, x : x + wall] = FLOOR
            room[zc - half : zc + half, x : x + wall] = ra * cols + ca
            door_cells[zc - half - 6 : zc + half + 6, x - 6 : x + wall + 6] = True
        else:  # horizontal wall between rows ra and rb
            z = zs[rb]
            lo, hi = xs[ca] + wall + half + 2, xs[ca] + wall + widths[ca] - half - 2
            xc = int(rng.integers(lo, hi + 1))
            labels[z : z + wall, xc - half : xc + half] = FLOOR
            room[z : z + wall, xc - half : xc + half] = ra * cols + ca
            door_cells[z - 6 : z + wall + 6, xc - half - 6 : xc + half + 6] = True

    landmarks: list[Landmark] = []
    for k, rm in enumerate(rooms):
        cats = ROOM_TYPES[rm.type][2]
        for _ in range(int(rng.integers(landmarks_per_room[0], landmarks_per_room[1] + 1))):
            mark = _place_landmark(rng, k, rm, cats, labels, door_cells, cell, len(landmarks))
            if mark is not None:
                landmarks.append(mark)
    return Scene(f"embedded_{seed:06d}", cell, labels, room, rooms, landmarks)


def _place_landmark(rng, k, rm: Room, cats, labels, door_cells, cell, index) -> Landmark | None:
    """A box against a random wall of room ``k``, clear of doors; None when it does not fit."""
    category = str(cats[int(rng.integers(len(cats)))])
    colour = str(list(COLOURS)[int(rng.integers(len(COLOURS)))])
    w, d = (int(v) for v in rng.integers(5, 13, 2))  # 0.5-1.2 m footprint
    ix0, iz0 = int(round(rm.x0 / cell)), int(round(rm.z0 / cell))
    ix1, iz1 = int(round(rm.x1 / cell)), int(round(rm.z1 / cell))
    for _ in range(10):
        side = int(rng.integers(4))
        if side in (0, 1):  # against the north (z0) or south (z1) wall
            x = int(rng.integers(ix0, max(ix0 + 1, ix1 - w)))
            z = iz0 if side == 0 else iz1 - d
        else:  # against the west (x0) or east (x1) wall
            z = int(rng.integers(iz0, max(iz0 + 1, iz1 - d)))
            x = ix0 if side == 2 else ix1 - w
        box = (slice(z, z + d), slice(x, x + w))
        if np.all(labels[box] == FLOOR) and not door_cells[box].any() and w < (ix1 - ix0) // 2 and d < (iz1 - iz0) // 2:
            labels[box] = LANDMARK + index
            return Landmark(category, colour, LANDMARK_HEIGHT[category], k,
                            x * cell, z * cell, (x + w) * cell, (z + d) * cell)
    return None
