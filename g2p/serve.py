"""Serve a trained Goal2Pixel model over the OpenAI chat-completions API (Hydra entry point)::

    python -m g2p.serve                                    # the model trained with the default groups
    python -m g2p.serve policy.params.checkpoint=runs/train/.../model paradigm=pixel port=8000
    python -m g2p.evaluate policy=openai policy.params.base_url=http://127.0.0.1:8000/v1 policy.params.model=g2p

The groups are evaluation's (model, paradigm, history, embedding, ``policy=vlm`` and its
checkpoint), so the server encodes a request exactly as the in-process policy does: the
user turn's text with its ``image_url`` parts in order is the App. A prompt with its images
(the padded canvas, then the history frames); the directive flags come from the canvas
layout of the first image and the trajectory flags from the overlay's dot colour on the
others, so a stock OpenAI client needs nothing special and ``policy=openai`` pointed here
makes ``policy=vlm``'s decisions. Decoding is greedy and constrained to the paradigm's
output language (``policy.params.constrained``), or the region rule where
``policy.params.decode=region`` says so (:class:`g2p.policies.VLMPolicy`).

Concurrent requests are batched: the first request opens a window of ``batch_wait_ms``;
everything that arrives in it (up to ``max_batch``) runs in one left-padded forward pass and
constrained decode. ``GET /metrics`` reports the queue depth, the batch sizes so far and the mean time of each
phase of a chat request (reading the body, decoding and encoding it, queueing and deciding,
building the answer);
``GET /v1/models`` and ``GET /version`` say what is served.

``POST /v1/navigate`` is the deployment (robot) interface: an RGB frame (PNG data URL), its
depth (base64 float32 metres), the pose and the instruction in; the decision out (the answer,
its pixel and region or actions, and the back-projected waypoint in the world frame), with
each client's executed trajectory and history frames kept server-side by ``client_id``.
"""
from __future__ import annotations

import asyncio
import base64
import json
import logging
import time
import uuid
from collections import Counter

import hydra
import numpy as np
from fastapi import FastAPI, HTTPException, Request
from fastapi.responses import JSONResponse
from omegaconf import OmegaConf

from g2p.agent import Trajectory, waypoint_from_pixel
from g2p.canvas import Region
from g2p.config import ServeConfig, register_configs
from g2p.history.overlay import dot_mask
from g2p.memo import ByContent
from g2p.paradigms import ACTION_WORDS, parse_output
from g2p.remote import image_from_data_url, keyed_image_from_data_url
from g2p.sim.protocol import Obs
from g2p.store import git_commit

log = logging.getLogger(__name__)


def parse_messages(msgs: list[dict], keys: list | None = None) -> tuple[list[str], tuple[str, ...], list[np.ndarray]]:
    """User turns (text with ``<image>`` where each image was), assistant answers, images in
    order (``keys``, when given, gets each image's content key appended)."""
    users, answers, images = [], [], []
    for m in msgs:
        role, content = m.get("role"), m.get("content")
        if role == "assistant":
            answers.append(content if isinstance(content, str) else "".join(p.get("text", "") for p in content or []))
        elif role == "user":
            parts = [{"type": "text", "text": content}] if isinstance(content, str) else content or []
            text = []
            for p in parts:
                if p.get("type") == "text":
                    text.append(p.get("text", ""))
                elif p.get("type") == "image_url":
                    text.append("<image>")
                    img, key = keyed_image_from_data_url(p["image_url"]["url"])
                    images.append(img)
                    if keys is not None:
                        keys.append(key)
                else:
                    raise ValueError(f"unsupported content part {p.get('type')!r}")
            users.append("".join(text))
        elif role != "system":
            raise ValueError(f"unsupported message role {role!r}")
    if not users or len(answers) != len(users) - 1:
        raise ValueError(f"need alternating user / assistant turns ending with a user turn; got {len(users)} user "
                         f"and {len(answers)} assistant turns")
    return users, tuple(answers), images


_MASKS = ByContent(lambda mask: mask.nbytes, 16 << 20)  # the history frames' dot masks, by their URL's digest


def _read_only(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


def encode_depth(depth: np.ndarray) -> str:
    """A depth frame as the deployment endpoint takes it: base64 of row-major little-endian float32 metres."""
    return base64.b64encode(np.ascontiguousarray(depth, dtype="<f4").tobytes()).decode()


def decode_depth(text: str, camera) -> np.ndarray:
    raw = np.frombuffer(base64.b64decode(text), dtype="<f4")
    if raw.size != camera.height * camera.width:
        raise ValueError(f"depth has {raw.size} values, the camera {camera.height}x{camera.width}")
    return raw.reshape(camera.height, camera.width).astype(np.float32)


class Batcher:
    """Dynamic batching: requests that arrive within one window share a forward pass."""

    def __init__(self, policy, max_batch: int, wait_s: float) -> None:
        self.policy, self.max_batch, self.wait_s = policy, max_batch, wait_s
        self.queue: asyncio.Queue = asyncio.Queue()
        self.sizes: Counter = Counter()
        self.inflight = 0  # requests received and not yet answered (parsing, queued or deciding)
        self.seconds: Counter = Counter()  # per phase of a chat request, summed (GET /metrics: mean ms)
        self.requests = 0

    async def submit(self, sample, round_: int) -> str:
        future = asyncio.get_running_loop().create_future()
        await self.queue.put((sample, round_, future))
        return await future

    async def run(self) -> None:
        while True:
            batch = [await self.queue.get()]
            deadline = time.perf_counter() + self.wait_s
            # wait for more only while other requests are on their way (a lone client never waits)
            while len(batch) < min(self.max_batch, self.inflight) and (left := deadline - time.perf_counter()) > 0:
                try:
                    batch.append(await asyncio.wait_for(self.queue.get(), left))
                except asyncio.TimeoutError:
                    break
            for round_ in sorted({r for _, r, _ in batch}):  # one grammar per pass
                group = [(s, f) for s, r, f in batch if r == round_]
                self.sizes[len(group)] += 1
                try:
                    texts = await asyncio.to_thread(self.policy.decide, [s for s, _ in group], round_)
                except Exception as e:  # noqa: BLE001 - every waiting request gets the error, the loop goes on
                    for _, f in group:
                        f.set_exception(e)
                    continue
                for (_, f), text in zip(group, texts):
                    f.set_result(text)


def make_app(policy, cfg: ServeConfig):
    """The FastAPI app around a :class:`g2p.policies.VLMPolicy` (built from ``cfg``)."""
    from g2p.model.inputs import Chat, encode_chat, trajectory_chat

    batcher = Batcher(policy, cfg.max_batch, cfg.batch_wait_ms / 1000)
    icfg = policy.input_cfg
    camera = cfg.sim.sim_config(cfg.dataset).camera
    clients: dict[str, Trajectory] = {}  # the deployment endpoint's histories, by client id
    app = FastAPI(title="g2p", version="1")

    @app.on_event("startup")
    async def start() -> None:
        app.state.worker = asyncio.create_task(batcher.run())

    @app.get("/v1/models")
    async def models() -> dict:
        return {"object": "list", "data": [{"id": cfg.served_model, "object": "model", "owned_by": "g2p"}]}

    @app.get("/version")
    async def version() -> dict:
        return {"version": f"g2p {git_commit()}", "paradigm": icfg.paradigm, "history": cfg.history.name}

    @app.get("/metrics")
    async def metrics() -> dict:
        n = max(batcher.requests, 1)
        return {"queue_depth": batcher.queue.qsize(), "batch_sizes": dict(batcher.sizes), "requests": batcher.requests,
                "mean_ms": {k: 1000 * v / n for k, v in batcher.seconds.items()}}

    @app.post("/v1/navigate")
    async def navigate(request: Request):
        """The robot interface: one observation in, the decision out; the client's history is
        kept here (``client_id``; ``reset: true`` starts a new episode)."""
        try:
            body = json.loads(await request.body())
            obs = Obs(image_from_data_url(body["rgb"]), decode_depth(body["depth"], camera),
                      np.asarray(body["position"], dtype=np.float64).reshape(3), float(body["heading"]))
            instruction, client = str(body["instruction"]), str(body.get("client_id", "default"))
        except (KeyError, ValueError, TypeError) as e:
            raise HTTPException(400, f"malformed observation: {e}; send rgb (PNG data URL), depth (base64 float32 "
                                     f"metres, row-major {camera.height}x{camera.width}), position [x, y, z], heading, "
                                     f"instruction") from None
        if body.get("reset") or client not in clients:
            clients[client] = Trajectory(camera, obs, keep_frames=True)
        else:
            clients[client].add(obs)
        answers: tuple[str, ...] = ()
        while True:  # action_pixel_seq asks a second round after Select_Pixel
            c = trajectory_chat(icfg, policy.history, instruction, obs.rgb, clients[client], answers)
            text = await batcher.submit(encode_chat(policy.tok, icfg, c, generate=True), len(answers) + 1)
            decision = parse_output(icfg.paradigm, text, len(answers) + 1)
            if not decision.select_pixel:
                break
            answers = (text,)
        out = {"client_id": client, "step": len(clients[client].positions) - 1, "answer": text, "failure": decision.failure,
               "actions": [ACTION_WORDS[a] for a in decision.actions], "coord": decision.coord, "region": None,
               "waypoint": None, "fallback": None}
        if decision.coord is not None:
            region = icfg.canvas.region_of(decision.coord)
            out["region"] = region.name
            if region == Region.RGB:
                point, out["fallback"] = waypoint_from_pixel(decision.coord, obs, camera, icfg.canvas)
                out["waypoint"] = None if point is None else [float(x) for x in point]
        return out

    @app.post("/v1/chat/completions")
    async def completions(request: Request):
        t = [time.perf_counter()]
        try:
            body = json.loads(await request.body())  # plain JSON: no model validation of megabytes of images
        except ValueError as e:
            raise HTTPException(400, f"malformed request: the body is not JSON ({e})") from None
        if body.get("model") not in (cfg.served_model, None):
            raise HTTPException(404, f"model {body.get('model')!r} is not served here; this serves {cfg.served_model!r}")
        def parse():  # image decoding and preprocessing, off the event loop so requests overlap
            keys: list[bytes] = []
            users, answers, images = parse_messages(body.get("messages") or [], keys)
            masks = [None] + [_MASKS(k, lambda img=img: _read_only(dot_mask(img))) if icfg.overlay else None
                              for img, k in zip(images[1:], keys[1:])]
            chat = Chat(users, answers, images, masks, [None] + keys[1:])  # a history frame's key fixes its mask too
            return encode_chat(policy.tok, icfg, chat, generate=True), len(users)

        batcher.inflight += 1
        t.append(time.perf_counter())
        try:
            sample, round_ = await asyncio.to_thread(parse)
            t.append(time.perf_counter())
            text = await batcher.submit(sample, round_)
            t.append(time.perf_counter())
        except (ValueError, KeyError, TypeError) as e:
            raise HTTPException(400, f"malformed request: {e}") from None
        finally:
            batcher.inflight -= 1
        text = text[: max(int(body.get("max_tokens") or 64), 1) * 8]
        completion = len(policy.tok(text, add_special_tokens=False)["input_ids"])
        t.append(time.perf_counter())
        batcher.requests += 1
        for phase, a, b in zip(("read_body", "parse_images_encode", "queue_and_decide", "respond"), t, t[1:]):
            batcher.seconds[phase] += b - a
        return JSONResponse({
            "id": f"chatcmpl-{uuid.uuid4().hex[:16]}", "object": "chat.completion", "created": int(time.time()),
            "model": cfg.served_model,
            "choices": [{"index": 0, "message": {"role": "assistant", "content": text}, "finish_reason": "stop"}],
            "usage": {"prompt_tokens": int(len(sample.input_ids)), "completion_tokens": completion,
                      "total_tokens": int(len(sample.input_ids)) + completion},
        })

    return app


register_configs()


@hydra.main(config_path="../conf", config_name="serve", version_base="1.3")
def main(raw) -> None:
    import uvicorn

    from g2p.calibrate import applied
    from g2p.policies import build_policy

    cfg, calibration = applied(OmegaConf.to_object(raw))  # +policy.params.stop_share, as an evaluation sets it
    if calibration:
        print(f"stop_share {calibration['stop_share']}: stop_threshold {calibration['stop_threshold']:.4f}", flush=True)
    policy = build_policy(cfg)
    if not hasattr(policy, "decide"):
        raise SystemExit(f"policy={cfg.policy.name} is not a model to serve; use policy=vlm")
    print(f"serving {cfg.served_model} ({cfg.paradigm.name}, history={cfg.history.name}) on http://{cfg.host}:"
          f"{cfg.port}/v1", flush=True)
    uvicorn.run(make_app(policy, cfg), host=cfg.host, port=cfg.port, log_level="warning")


if __name__ == "__main__":
    main()
