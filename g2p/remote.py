"""A VLM behind an OpenAI-compatible endpoint as a policy (``policy=openai``).

The request carries exactly what the in-process ``vlm`` policy encodes
(:func:`g2p.model.inputs.chat`): the paradigm's App. A prompt, the padded current canvas and
the history frames with their trajectory overlay, in prompt order, as PNG ``image_url``
parts of one user turn (and, for ``action_pixel_seq``, the round-1 answer and the round-2
turn). Any server speaking the chat-completions API answers it: vLLM, SGLang, LMDeploy, a
hosted model, or the trained model itself behind :mod:`g2p.serve`.

* Decoding is greedy (``temperature=0``), ``max_tokens`` from the paradigm's longest answer;
  with ``guided=regex`` the paradigm's output language goes along as vLLM / SGLang's
  ``guided_regex``; the agent's parser validates every answer either way.
* Every request is retried with exponential backoff on 429, 5xx, timeouts and connection
  errors; when the retries run out the evaluation stops (:class:`EndpointUnavailable`) without
  recording the episode, so a rerun resumes it. A body that is not a completion (malformed,
  empty) is a counted failure of that call, never a crash.
* Responses are cached on disk keyed by (model, the prompt's text, the images' hashes, the
  decoding parameters): a rerun, resume or rescore asks nothing twice.
* The API key is read from the environment variable ``api_key_env`` names; it is never in a
  config, record, log, cache entry or provenance file.
"""
from __future__ import annotations

import base64
import copy
import hashlib
import io
import json
import logging
import os
import re
import struct
import time
import zlib
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from urllib.parse import urlsplit, urlunsplit

import numpy as np
from PIL import Image

from g2p.memo import ByContent, array_key, digest
from g2p.paradigms import output_forms
from g2p.store import atomic_write

log = logging.getLogger(__name__)
RETRYABLE_STATUS = (408, 409, 429, 500, 502, 503, 504)


class EndpointUnavailable(RuntimeError):
    """The endpoint did not answer within the retries: the evaluation stops, the episode unrecorded."""


_PNGS = ByContent(len, 32 << 20)  # history frames go out again and again
_DECODED = ByContent(lambda a: a.nbytes, 64 << 20)  # ... and come in again and again (g2p.serve)


def png_data_url(img: np.ndarray, key: bytes | None = None) -> str:
    """An RGB frame as a lossless PNG data URL, by content (:class:`g2p.memo.ByContent`;
    ``key``: a digest known to fix the frame, else its bytes are digested)."""
    return _PNGS(array_key(img) if key is None else key, lambda: _png_data_url(img))


def _png_data_url(img: np.ndarray) -> str:
    """Written directly (unfiltered rows, zlib level 1): 3-4x faster than PIL's adaptive
    filtering for about the same size on rendered frames."""
    a = np.ascontiguousarray(img, dtype=np.uint8)
    if a.ndim != 3 or a.shape[2] != 3:
        raise ValueError(f"an image must be (H, W, 3) uint8 RGB, got {a.shape}")
    h, w, _ = a.shape
    rows = np.concatenate([np.zeros((h, 1), np.uint8), a.reshape(h, w * 3)], axis=1)  # filter byte 0 per row

    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)

    png = (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0))
           + chunk(b"IDAT", zlib.compress(rows.tobytes(), 1)) + chunk(b"IEND", b""))
    return "data:image/png;base64," + base64.b64encode(png).decode()


def _plain_png(raw: bytes) -> np.ndarray | None:
    """The pixels of a PNG as :func:`_png_data_url` writes it (8-bit RGB, not interlaced, every
    row unfiltered), read with one inflate (0.5 ms against PIL's 2 ms for a canvas); None for
    any other PNG, which PIL then reads."""
    if raw[:8] != b"\x89PNG\r\n\x1a\n" or raw[12:16] != b"IHDR":
        return None
    w, h, depth, colour, _, _, interlace = struct.unpack(">IIBBBBB", raw[16:29])
    if (depth, colour, interlace) != (8, 2, 0):
        return None
    idat, i = [], 8
    while i + 8 <= len(raw):
        n, kind = struct.unpack(">I4s", raw[i:i + 8])
        if kind == b"IDAT":
            idat.append(raw[i + 8:i + 8 + n])
        i += 12 + n
    try:
        rows = np.frombuffer(zlib.decompress(b"".join(idat)), np.uint8)
    except zlib.error:
        return None
    if rows.size != h * (1 + 3 * w):
        return None
    rows = rows.reshape(h, 1 + 3 * w)
    if rows[:, 0].any():  # a filtered row: PIL undoes the filters
        return None
    return rows[:, 1:].reshape(h, w, 3).copy()


def image_from_data_url(url: str) -> np.ndarray:
    """The RGB array of a base64 image data URL, by content (read-only)."""
    return keyed_image_from_data_url(url)[0]


def keyed_image_from_data_url(url: str) -> tuple[np.ndarray, bytes]:
    """:func:`image_from_data_url` and the URL's digest, a key that fixes the image."""
    head, _, data = url.partition(",")
    if not head.startswith("data:image/") or ";base64" not in head:
        raise ValueError(f"an image must be a base64 data URL (data:image/png;base64,...), got {url[:40]!r}")

    def decode() -> np.ndarray:
        raw = base64.b64decode(data)
        a = _plain_png(raw)
        if a is None:
            a = np.asarray(Image.open(io.BytesIO(raw)).convert("RGB"))
        a.setflags(write=False)
        return a

    key = digest(url)
    return _DECODED(key, decode), key


def messages(users: list[str], answers: tuple[str, ...], images: list[np.ndarray],
             keys: list[bytes | None] | None = None) -> list[dict]:
    """Chat-completions messages: each ``<image>`` of the user turns becomes the next image, in
    order. ``keys`` (a :class:`g2p.model.inputs.Chat`'s): the images' content keys, so a history
    frame's PNG is found without digesting it; an image without one (the current canvas, new at
    every call) is encoded without being kept."""
    if keys is not None and len(keys) != len(images):
        raise ValueError(f"{len(keys)} image keys for {len(images)} images")
    if keys is None:  # by the images' own digests
        queue = [png_data_url(img) for img in images]
    else:  # by the keys given; an unkeyed image is not kept
        queue = [png_data_url(img, k) if k is not None else _png_data_url(img) for img, k in zip(images, keys)]
    out = []
    for i, text in enumerate(users):
        parts = []
        for j, piece in enumerate(text.split("<image>")):
            if j:
                if not queue:
                    raise ValueError(f"the prompt has more <image> slots than the {len(images)} images given")
                parts.append({"type": "image_url", "image_url": {"url": queue.pop(0)}})
            if piece:
                parts.append({"type": "text", "text": piece})
        out.append({"role": "user", "content": parts})
        if i < len(answers):
            out.append({"role": "assistant", "content": answers[i]})
    if queue:
        raise ValueError(f"{len(queue)} images left over: the prompt has fewer <image> slots than images")
    return out


def output_regex(paradigm: str, round: int = 1) -> str:
    """The paradigm's output language as a regular expression (``guided_regex``)."""
    return "|".join(re.escape(form).replace("0", r"\d") for form in output_forms(paradigm, round))


def public_url(url: str) -> str:
    """``url`` without credentials or query (what provenance may say about an endpoint)."""
    p = urlsplit(url)
    return urlunsplit((p.scheme, p.hostname + (f":{p.port}" if p.port else "") if p.hostname else "", p.path, "", ""))


class ResponseCache:
    """One JSON file per request key under ``folder`` (written atomically)."""

    def __init__(self, folder: str | Path | None) -> None:
        self.folder = Path(folder) if folder else None

    @staticmethod
    def key(model: str, msgs: list[dict], decoding: dict) -> str:
        def strip(part):  # images by their hash, not their bytes
            if part.get("type") == "image_url":
                return {"image_sha256": hashlib.sha256(part["image_url"]["url"].encode()).hexdigest()}
            return part

        body = [{**m, "content": [strip(p) for p in m["content"]] if isinstance(m["content"], list) else m["content"]}
                for m in msgs]
        return hashlib.sha256(json.dumps({"model": model, "messages": body, "decoding": decoding},
                                         sort_keys=True).encode()).hexdigest()

    def get(self, key: str) -> dict | None:
        if self.folder is None or not (path := self.folder / key[:2] / f"{key}.json").exists():
            return None
        return json.loads(path.read_text())

    def put(self, key: str, entry: dict) -> None:
        if self.folder is not None:
            atomic_write(self.folder / key[:2] / f"{key}.json", lambda p: p.write_text(json.dumps(entry)))


def post_completion(client, body: dict):
    """POST ``body`` (plain JSON: the messages as :func:`messages` builds them) to the client's
    ``/chat/completions``, parsed as a ``ChatCompletion``. The client's generic ``post`` (its
    documented route for any endpoint, with the same errors) skips the typed re-walk that
    ``chat.completions.create`` makes of every message part: 6-8 ms of a loopback request
    with four images, more than the HTTP exchange itself."""
    from openai.types.chat import ChatCompletion

    return client.post("/chat/completions", cast_to=ChatCompletion, body=body)


class OpenAIPolicy:
    """``policy=openai``: the paradigm's answer from a chat-completions endpoint."""

    name = "openai"
    needs_frames = True
    parallel = True  # evaluation workers each keep one request in flight: workers bound the concurrency

    def __init__(self, input_cfg, history, base_url: str, model: str, api_key_env: str = "OPENAI_API_KEY",
                 timeout: float = 60.0, retries: int = 5, backoff: float = 0.5, cache: str | None = None,
                 guided: str = "none", max_tokens: int | None = None) -> None:
        if guided not in ("none", "regex"):
            raise ValueError(f"policy.params.guided={guided!r}: choose none or regex (vLLM / SGLang guided_regex)")
        if retries < 0 or timeout <= 0:
            raise ValueError(f"policy.params need retries >= 0 and timeout > 0, got {retries}, {timeout}")
        from openai import OpenAI

        self.input_cfg, self.history, self.model, self.guided = input_cfg, history, model, guided
        self.paradigm = input_cfg.paradigm
        self.retries, self.backoff, self.cache = retries, backoff, ResponseCache(cache)
        rounds = (1, 2) if self.paradigm == "action_pixel_seq" else (1,)
        self.max_tokens = max_tokens or max(len(f) for r in rounds for f in output_forms(self.paradigm, r)) + 2
        self.client = OpenAI(base_url=base_url, api_key=os.environ.get(api_key_env) or "EMPTY", timeout=timeout,
                             max_retries=0)
        self.stats: dict[str, float] = {}

    @classmethod
    def from_config(cls, cfg, base_url: str, model: str, **params) -> "OpenAIPolicy":
        from g2p.config import model_inputs

        return cls(model_inputs(cfg), cfg.history.build(cfg.max_images), base_url, model, **params)

    @classmethod
    def check(cls, base_url: str | None = None, model: str | None = None, timeout: float = 60.0, **_) -> None:
        cls.endpoint(base_url, model, timeout)

    @classmethod
    def identity(cls, base_url: str | None = None, model: str | None = None, timeout: float = 60.0, **_) -> dict:
        return {"endpoint": cls.endpoint(base_url, model, timeout)}

    @staticmethod
    def endpoint(base_url: str | None, model: str | None, timeout: float = 60.0) -> dict:
        """The endpoint's model id and version; a clear error when it cannot be reached or lacks ``model``."""
        import httpx

        if not base_url or not model:
            raise ValueError("policy=openai needs policy.params.base_url=http://host:port/v1 and policy.params.model=...")
        try:
            listed = httpx.get(f"{base_url.rstrip('/')}/models", timeout=min(timeout, 10.0))
            listed.raise_for_status()
        except httpx.HTTPError as e:
            raise EndpointUnavailable(f"policy.params.base_url={public_url(base_url)} does not answer GET /models "
                                      f"({type(e).__name__}: {e}); start the server (python -m g2p.serve ...) or "
                                      f"point base_url at one") from None
        ids = [m.get("id") for m in listed.json().get("data", [])]
        if ids and model not in ids:
            raise ValueError(f"policy.params.model={model!r} is not served at {public_url(base_url)}; it serves {ids}")
        version = None
        try:
            root = base_url.rstrip("/").removesuffix("/v1")
            got = httpx.get(f"{root}/version", timeout=min(timeout, 10.0))
            version = got.json().get("version") if got.status_code == 200 else None
        except (httpx.HTTPError, ValueError):
            pass
        return {"url": public_url(base_url), "model": model, "server_version": version}

    # --- one episode ------------------------------------------------------------------------------
    def reset(self, episode, sim) -> None:
        self.stats = {"requests": 0, "cache_hits": 0, "retries": 0, "request_failures": 0, "prompt_tokens": 0,
                      "completion_tokens": 0, "latency_s": 0.0}

    def episode_stats(self) -> dict:
        """What the episode's record adds (prefixed ``remote_``)."""
        return {**{f"remote_{k}": v for k, v in self.stats.items()},
                "remote_tokens": self.stats["prompt_tokens"] + self.stats["completion_tokens"]}

    def fork(self) -> "OpenAIPolicy":
        """An instance for a concurrent episode: the client and the cache shared, its own counts."""
        twin = copy.copy(self)
        twin.stats = {}
        return twin

    @staticmethod
    def answer_all(policies: list["OpenAIPolicy"], views: list) -> list[str]:
        """Concurrent episodes' calls (:func:`g2p.agent.run_episodes`) as concurrent requests, one
        in flight per episode (a batching server answers them in one forward pass)."""
        if len(views) == 1:
            return [policies[0].answer(views[0])]
        with ThreadPoolExecutor(len(views)) as pool:
            return list(pool.map(lambda pv: pv[0].answer(pv[1]), zip(policies, views)))

    def answer(self, view) -> str:
        from g2p.model.inputs import trajectory_chat

        c = trajectory_chat(self.input_cfg, self.history, view.episode.instruction.text, view.obs.rgb, view.trajectory,
                            view.answers)
        msgs = messages(c.users, c.answers, c.images, c.keys)
        decoding = {"temperature": 0.0, "max_tokens": self.max_tokens}
        if self.guided == "regex":
            decoding["guided_regex"] = output_regex(self.paradigm, view.round)
        key = ResponseCache.key(self.model, msgs, decoding)
        if (hit := self.cache.get(key)) is not None:
            self.stats["cache_hits"] += 1
            return hit["text"]
        entry = self._ask(msgs, decoding)
        if entry is None:  # not a completion: a counted failure of this call (the parser sees an empty answer)
            self.stats["request_failures"] += 1
            return ""
        self.cache.put(key, entry)
        return entry["text"]

    def _ask(self, msgs: list[dict], decoding: dict) -> dict | None:
        import openai

        body = {"model": self.model, "messages": msgs, **decoding}
        for attempt in range(self.retries + 1):
            t0 = time.perf_counter()
            try:
                self.stats["requests"] += 1
                resp = post_completion(self.client, body)
                self.stats["latency_s"] += time.perf_counter() - t0
                return self._entry(resp)
            except (openai.APIConnectionError, openai.APITimeoutError, openai.RateLimitError,
                    openai.InternalServerError) as e:
                reason = e
            except openai.APIStatusError as e:
                if e.status_code not in RETRYABLE_STATUS:
                    log.warning("endpoint refused a request (%s); counted as a failed call", e.status_code)
                    return None
                reason = e
            except (openai.APIResponseValidationError, ValueError, KeyError, TypeError) as e:
                log.warning("endpoint answered something that is not a completion (%s); counted as a failed call",
                            type(e).__name__)
                return None
            self.stats["latency_s"] += time.perf_counter() - t0
            if attempt == self.retries:
                raise EndpointUnavailable(f"the endpoint failed {self.retries + 1} times in a row (last: "
                                          f"{type(reason).__name__}: {str(reason)[:200]}); the episode is not recorded, "
                                          f"rerun to resume once it is back") from None
            self.stats["retries"] += 1
            time.sleep(self.backoff * 2 ** attempt)
        return None

    def _entry(self, resp) -> dict | None:
        choices = getattr(resp, "choices", None)
        if not choices or choices[0].message is None or not isinstance(choices[0].message.content, (str, type(None))):
            return None
        text = (choices[0].message.content or "")[: 4 * self.max_tokens]  # a runaway answer cannot flood a record
        usage = getattr(resp, "usage", None)
        prompt, completion = (usage.prompt_tokens or 0, usage.completion_tokens or 0) if usage else (0, 0)
        self.stats["prompt_tokens"] += prompt
        self.stats["completion_tokens"] += completion
        return {"text": text, "prompt_tokens": prompt, "completion_tokens": completion}
