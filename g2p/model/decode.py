"""Greedy decoding of an answer, constrained to the paradigm's output language (Sec. 3.3).

:class:`OutputGrammar` is a token trie over :func:`g2p.paradigms.output_forms` (each digit a
wildcard over the ten digit tokens) ending in ``<|im_end|>``. With ``constrained=True`` every
step takes the best-scoring token the trie allows, so the text always parses; with
``constrained=False`` decoding is free greedy up to ``max_new_tokens`` and the caller's parser
validates (and counts) what came out. The semantic embeddings act here exactly as in
training, because the prompt is embedded by :meth:`Goal2PixelVLM.embed` before prefill.

:func:`region_first` is a second decision rule for the pixel paradigm (the paper does not say
how it decodes; greedy is this suite's default): each directive code's exact answer is scored
as a whole, a directive is answered where its probability crosses a threshold, and otherwise
the pixel is decoded greedily inside the RGB image (:class:`DigitWindow`). Digit-by-digit
greedy follows the one string that holds the most mass, and a directive code is one string
while a forward answer spreads over many: a model with 84 % of its mass on forward pixels and
2 % on STOP's string answered STOP for 41 % of a held-out sample (docs/cpu_instrument.md,
sections 13-14).
"""
from __future__ import annotations

from dataclasses import dataclass

import torch
from transformers import DynamicCache

from g2p.canvas import format_coordinate, parse_coordinate
from g2p.memo import ByContent, digest
from g2p.model.tokenizer import IM_END, IMAGE_TOKEN_ID, digit_token_ids
from g2p.paradigms import output_forms

WILDCARD = -1


class OutputGrammar:
    """Token trie of one paradigm round's answers: ``allowed(node)`` and ``advance(node, id)``."""

    def __init__(self, tok, paradigm: str, round: int = 1) -> None:
        self.digits = digit_token_ids(tok)
        self.eos = tok.convert_tokens_to_ids(IM_END)
        self.nodes: list[dict[int, int]] = [{}]
        for form in output_forms(paradigm, round):
            node = 0
            for t in tok(form, add_special_tokens=False)["input_ids"] + [self.eos]:
                key = WILDCARD if t in self.digits else t
                node = self.nodes[node].setdefault(key, len(self.nodes))
                if node == len(self.nodes):
                    self.nodes.append({})
        self.depth = max(len(tok(f, add_special_tokens=False)["input_ids"]) for f in output_forms(paradigm, round)) + 1

    def allowed(self, node: int) -> list[int]:
        keys = self.nodes[node]
        return [k for k in keys if k != WILDCARD] + (self.digits if WILDCARD in keys else [])

    def advance(self, node: int, token: int) -> int:
        keys = self.nodes[node]
        return keys[token] if token in keys else keys[WILDCARD]


def answer_vocabulary(tok, paradigm: str) -> list[int]:
    """Every token an answer of ``paradigm`` can hold (each round's :class:`OutputGrammar`, the
    end token included), sorted: the tokens ``loss.vocab=answer`` takes the cross-entropy over."""
    rounds = (1, 2) if paradigm == "action_pixel_seq" else (1,)
    return sorted({t for r in rounds for g in [OutputGrammar(tok, paradigm, r)] for n in range(len(g.nodes))
                   for t in g.allowed(n)})


def answer_columns(vocab: list[int] | None, ids: list[int]) -> list[int]:
    """Where the tokens ``ids`` are among the logits of ``vocab`` (:func:`answer_vocabulary`'s, as
    ``loss.vocab=answer`` computes them); ``vocab`` None (the full vocabulary): ``ids`` themselves."""
    return list(ids) if vocab is None else [vocab.index(t) for t in ids]


class PromptPrefix:
    """Prefix caching (vLLM's automatic prefix caching, in two levels). The key/value states of
    the tokens every prompt starts with (:func:`g2p.model.inputs.prompt_prefix`: the chat header
    and App. A's text up to the instruction) are computed once. Each prompt's *lead*, what
    follows them up to its first image or its first token of ``volatile`` (the digits a
    template states the step count in), is the instruction and the template's text around it:
    the same at every decision of an episode. Its states are computed at the episode's first
    decision from the shared ones and kept by the lead's content (least recently used out,
    ``max_bytes`` in all), so a prefill runs only the images and what follows them. Causal
    attention makes a prefix's states those the full prefill computes."""

    def __init__(self, model, ids: list[int], volatile: tuple[int, ...] = (), max_bytes: int = 64 << 20) -> None:
        self.model = model
        self.ids = torch.tensor(ids, dtype=torch.long, device=model.device)
        self.ends = torch.tensor([IMAGE_TOKEN_ID, *volatile], dtype=torch.long, device=model.device)
        with torch.no_grad():
            out = model.model.language_model(inputs_embeds=model.get_input_embeddings()(self.ids[None]), use_cache=True)
        self.states = [(k, v) for k, v, *_ in out.cache]
        self.leads = ByContent(lambda states: sum(k.nbytes + v.nbytes for k, v in states), max_bytes)

    def __len__(self) -> int:
        return len(self.ids)

    def starts(self, ids: torch.Tensor, mask: torch.Tensor) -> torch.Tensor | None:
        """Where each left-padded row's tokens begin, if every row starts with the prefix and
        has a token after it (else ``None``: the full prefill)."""
        begin, p = mask.argmax(-1), len(self.ids)
        if p == 0 or int(begin.max()) + p >= ids.shape[1]:
            return None
        rows = ids[torch.arange(len(ids), device=ids.device)[:, None], begin[:, None] + torch.arange(p, device=ids.device)]
        return begin if bool((rows == self.ids).all()) else None

    def cache(self, n: int) -> DynamicCache:
        return DynamicCache(ddp_cache_data=[(k.expand(n, -1, -1, -1), v.expand(n, -1, -1, -1)) for k, v in self.states])

    def lead_end(self, row: torch.Tensor) -> int:
        """Where the lead of ``row`` (one prompt's tokens, no padding, beginning with the shared
        prefix) ends: at its first image or volatile token after the prefix (``len(self)``: no lead)."""
        ends = torch.nonzero(torch.isin(row[len(self.ids):], self.ends))
        return len(self.ids) + int(ends[0, 0]) if len(ends) else len(self.ids)

    @torch.no_grad()
    def rows_cache(self, ids: torch.Tensor, begin: torch.Tensor) -> tuple[torch.Tensor, DynamicCache]:
        """Per left-padded row, how many of its tokens the cache holds (prefix and lead), and one
        cache of them all: each row's states right-aligned, zeros before them (the mask of
        :func:`prefill` skips them). The leads not kept are computed together, in one pass."""
        p = len(self.ids)
        rows = [ids[i, b:] for i, b in enumerate(begin.tolist())]
        ends = [self.lead_end(r) for r in rows]
        keys = [digest(r[:e].cpu().numpy()) if e > p else None for r, e in zip(rows, ends)]
        found = {k: self.leads.get(k) for k in dict.fromkeys(keys) if k is not None}
        todo = {k: r[p:e] for r, e, k in zip(rows, ends, keys) if k is not None and found[k] is None}
        if todo:
            found.update(self._compute(todo))
        states = [self.states if k is None else found[k] for k in keys]
        width = max(ends)
        cache = [tuple(torch.cat([_left_pad(s[layer][j], width - e) for e, s in zip(ends, states)]) for j in (0, 1))
                 for layer in range(len(self.states))]
        lengths = torch.tensor(ends, device=ids.device)
        return lengths, DynamicCache(ddp_cache_data=cache)

    def _compute(self, todo: dict[bytes, torch.Tensor]) -> dict[bytes, list]:
        """The states of new leads (key -> the lead's tokens after the shared prefix), in one
        pass: left-padded among themselves after the shared prefix's states, then each kept
        without its padding."""
        p, n = len(self.ids), max(len(t) for t in todo.values())
        pads = [n - len(t) for t in todo.values()]
        tokens = torch.stack([_left_pad(t, k) for t, k in zip(todo.values(), pads)])
        after = torch.arange(n, device=tokens.device)[None] >= torch.tensor(pads, device=tokens.device)[:, None]
        mask = torch.cat([tokens.new_ones((len(todo), p)), after.long()], dim=1)
        out = self.model.model.language_model(inputs_embeds=self.model.get_input_embeddings()(tokens), attention_mask=mask,
                                              position_ids=(mask.cumsum(-1) - 1)[:, p:], cache=self.cache(len(todo)),
                                              use_cache=True)
        layers = [(k, v) for k, v, *_ in out.cache]
        new = {}
        for i, (key, pad) in enumerate(zip(todo, pads)):
            new[key] = [tuple(torch.cat([x[i:i + 1, :, :p], x[i:i + 1, :, p + pad:]], dim=2) for x in layer)
                        for layer in layers]
            self.leads.put(key, new[key])
        return new


def _left_pad(x: torch.Tensor, n: int) -> torch.Tensor:
    """``x`` with ``n`` zeros before it along its sequence axis (the last of a token row, the
    third of a ``(1, heads, length, dim)`` key/value state)."""
    return torch.nn.functional.pad(x, (n, 0) if x.dim() == 1 else (0, 0, n, 0))


@dataclass(frozen=True)
class DigitWindow:
    """Bounds on each number of a digit answer: ``lo[j] <= number j <= hi[j]`` (each number
    ``width`` digits, the pixel paradigm's ``XXX, YYY``). :meth:`filter` keeps the digits of
    ``allowed`` that a prefix of ``typed`` digits can still complete inside the bounds."""

    lo: tuple[int, ...]
    hi: tuple[int, ...]
    digit_ids: tuple[int, ...]  # the token of "0" .. "9"
    width: int = 3

    def filter(self, allowed: list[int], typed: list[int]) -> list[int]:
        k = len(typed)
        if k >= self.width * len(self.lo) or not set(self.digit_ids) & set(allowed):
            return allowed
        j, p = divmod(k, self.width)
        prefix = 0
        for d in typed[j * self.width:]:
            prefix = prefix * 10 + d
        span = 10 ** (self.width - p - 1)  # the numbers one more digit leaves open: [x * span, x * span + span)
        keep = {self.digit_ids[d] for d in range(10)
                if (prefix * 10 + d) * span <= self.hi[j] and (prefix * 10 + d + 1) * span > self.lo[j]}
        return [t for t in allowed if t in keep or t not in self.digit_ids]


@dataclass(frozen=True)
class Generation:
    """Per sample: the answer text, its tokens, and each token's log-probability under the
    model's unconstrained distribution (low values flag answers the grammar forced)."""

    texts: list[str]
    tokens: list[list[int]]
    logprobs: list[list[float]]


@torch.no_grad()
def prefill(model, batch: dict[str, torch.Tensor], prefix: PromptPrefix | None = None):
    """The prompt through the model: ``(attention mask, position ids, cache, last hidden state
    per row)``, from ``prefix``'s cached states when every row begins with it; the images'
    visual features from ``batch["image_features"]`` where the caller has them."""
    mask = batch["attention_mask"]
    embeds = model.embed(batch["input_ids"], batch["pixel_values"], batch["image_flags"], batch.get("image_features"))
    begin = prefix.starts(batch["input_ids"], mask) if prefix is not None else None
    if begin is None:
        pos = (mask.cumsum(-1) - 1).clamp(min=0)
        out = model.model.language_model(inputs_embeds=embeds, attention_mask=mask, position_ids=pos, use_cache=True)
    else:  # each row after its kept prefix, left-padded among themselves, attends to the prefix's cached states
        lengths, cache = prefix.rows_cache(batch["input_ids"], begin)
        kept, width = int(lengths.max()), mask.shape[1]
        keep = width - int((begin + lengths).min())
        cols = torch.arange(width - keep, width, device=mask.device)
        held = torch.arange(kept, device=mask.device)[None] >= (kept - lengths)[:, None]
        mask = torch.cat([held.to(mask.dtype), (cols[None] >= (begin + lengths)[:, None]).to(mask.dtype)], dim=1)
        pos = (mask.cumsum(-1) - 1).clamp(min=0)[:, kept:]
        out = model.model.language_model(inputs_embeds=embeds[:, width - keep:], attention_mask=mask, position_ids=pos,
                                         cache=cache, use_cache=True)
    return mask, pos, out.cache, out.last_hidden_state[:, -1]


@torch.no_grad()
def greedy(model, batch: dict[str, torch.Tensor], tok, grammar: OutputGrammar | None,
           max_new_tokens: int = 32, scores: bool = True, prefix: PromptPrefix | None = None) -> Generation:
    """Greedy answers for a left-padded batch (:func:`g2p.model.inputs.collate` with
    ``left_pad=True``); ``grammar=None`` decodes freely.

    ``scores=False`` with a grammar skips the log-probabilities (``logprobs`` stay empty):
    each step then scores only the tokens the grammar allows (a few of 151k), the same
    choice at a fraction of the cost of the full vocabulary head, and the tokens the grammar
    then forces on every row (the ``, `` of a pixel answer) go into the next forward pass with
    the chosen one, so "XXX, YYY" takes five forward passes after the prefill instead of eight,
    and the forced ``<|im_end|>`` none. With ``prefix`` the prefill starts from its cached
    states when every row begins with it."""
    state = prefill(model, {k: v.to(model.device) for k, v in batch.items()}, prefix)
    return _decode(model, state, tok, grammar, max_new_tokens, scores, None)


def _decode(model, state, tok, grammar: OutputGrammar | None, max_new_tokens: int, scores: bool,
            window: DigitWindow | None, mean_digits: bool = False) -> Generation:
    """:func:`greedy`'s token loop from a :func:`prefill` state; with ``window`` (and a grammar)
    the digits keep each number inside its bounds. ``mean_digits`` (with a window
    and ``scores=False``) writes each number as the mean of its leading digit's distribution
    (renormalised over the digits the window allows, each digit standing for the middle of the
    numbers it begins) instead of digit-by-digit argmax, clamped to the window: the expected
    number under the model's coarse distribution, which is what a coordinate error rewards;
    its remaining digits follow as forced tokens."""
    mask, pos, cache, hidden = state
    n = len(mask)
    nodes, done = [0] * n, [False] * n
    tokens: list[list[int]] = [[] for _ in range(n)]
    logprobs: list[list[float]] = [[] for _ in range(n)]
    eos = tok.convert_tokens_to_ids(IM_END)
    steps = grammar.depth if grammar is not None else max_new_tokens
    head = model.lm_head.weight
    jump = grammar is not None and not scores  # forced tokens go in without being scored
    value = {t: d for d, t in enumerate(window.digit_ids)} if window is not None else {}
    planned: list[list[int]] = [[] for _ in range(n)]  # mean_digits: the digits of a number being written

    def options(i: int) -> list[int]:
        if done[i]:
            return [eos]
        if planned[i]:
            return planned[i][:1]
        a = grammar.allowed(nodes[i])
        return a if window is None else window.filter(a, [value[t] for t in tokens[i] if t in value])

    for _ in range(steps):
        if jump:
            nxt = torch.empty(n, dtype=torch.long, device=hidden.device)
            groups: dict[tuple[int, ...], list[int]] = {}
            for i in range(n):
                groups.setdefault(tuple(options(i)), []).append(i)
            for allowed, rows in groups.items():  # the rows at one grammar node: one small matmul
                a = torch.tensor(allowed, device=hidden.device)
                z = hidden[rows] @ head[a].T
                if mean_digits and len(allowed) > 1 and all(t in value for t in allowed):
                    span = 10 ** (window.width - 1)
                    d = torch.tensor([value[t] for t in allowed], dtype=z.dtype, device=z.device)
                    mean = (z.softmax(-1) @ (d * span + span / 2)).tolist()
                    for i, m in zip(rows, mean):
                        j = sum(t in value for t in tokens[i]) // window.width
                        number = f"{min(max(int(m), window.lo[j]), window.hi[j]):0{window.width}d}"
                        planned[i] = [window.digit_ids[int(c)] for c in number]  # each popped as it is fed
                        nxt[i] = planned[i][0]
                else:
                    nxt[rows] = a[z.argmax(-1)]
        else:
            logits = model.lm_head(hidden).float()
            logp = logits.log_softmax(-1)
            if grammar is not None:
                allow = torch.full_like(logits, float("-inf"))
                for i in range(n):
                    allow[i, options(i)] = 0.0
                logits = logits + allow
            nxt = logits.argmax(-1)
        feed = [nxt.tolist()]
        while True:  # with jump, the tokens the grammar then forces on every row join the same forward pass
            for i, t in enumerate(feed[-1]):
                if done[i]:
                    continue
                if t == eos:
                    done[i] = True
                    continue
                tokens[i].append(t)
                if planned[i] and planned[i][0] == t:
                    planned[i].pop(0)
                if scores or grammar is None:
                    logprobs[i].append(float(logp[i, t]))
                if grammar is not None:
                    nodes[i] = grammar.advance(nodes[i], t)
            if all(done) or not jump:
                break
            forced = [options(i) for i in range(n)]
            if any(len(a) != 1 for a in forced):
                break
            feed.append([a[0] for a in forced])
        if all(done):
            break
        ids = torch.tensor(feed, device=hidden.device).T  # (n, tokens fed)
        mask = torch.cat([mask, mask.new_ones((n, ids.shape[1]))], dim=1)
        pos = pos[:, -1:] + torch.arange(1, ids.shape[1] + 1, device=pos.device)
        out = model.model.language_model(input_ids=ids, attention_mask=mask, position_ids=pos, cache=cache,
                                         use_cache=True)
        cache, hidden = out.cache, out.last_hidden_state[:, -1]
    return Generation([tok.decode(t) for t in tokens], tokens, logprobs)


@torch.no_grad()
def answer_scores(model, state, tok, grammar: OutputGrammar, answers: list[str]) -> torch.Tensor:
    """``(rows, len(answers))``: each answer's log-probability as the whole answer under the
    grammar (at each node the model's distribution renormalised over the tokens the trie
    allows, so a forced token is certain), all rows and answers in one forward pass from the
    :func:`prefill` state; at each node only the allowed tokens are scored, not the whole vocabulary
    (the full head over every answer position was 88 % of a region-rule decision's time)."""
    mask, pos, cache, hidden = state
    n, k = len(mask), len(answers)
    seqs = [tok(a, add_special_tokens=False)["input_ids"] for a in answers]
    if len({len(q) for q in seqs}) != 1:
        raise ValueError(f"answers {answers!r} must be of one token length to be scored together")
    ids = torch.tensor(seqs, device=hidden.device).repeat(n, 1)  # row-major: row r's answers at r*k .. r*k+k-1
    rep = torch.arange(n, device=hidden.device).repeat_interleave(k)
    grown = torch.cat([mask[rep], mask.new_ones((n * k, ids.shape[1] - 1))], dim=1)
    steps = pos[rep, -1:] + torch.arange(1, ids.shape[1], device=pos.device)
    out = model.model.language_model(input_ids=ids[:, :-1], attention_mask=grown, position_ids=steps,
                                     cache=DynamicCache(ddp_cache_data=[(kk[rep], vv[rep]) for kk, vv, *_ in cache]),
                                     use_cache=True)
    states = torch.cat([hidden[rep, None], out.last_hidden_state], dim=1)  # the state predicting each answer token
    head = model.lm_head.weight  # only the tokens a node allows are scored (a few of 151k), as _decode does
    total = torch.zeros(n * k, device=hidden.device)
    for a, seq in enumerate(seqs):
        node = 0
        for t, token in enumerate(seq):
            options = grammar.allowed(node)
            if token not in options and WILDCARD not in grammar.nodes[node]:
                raise ValueError(f"answer {answers[a]!r} is outside the paradigm's output language")
            if len(options) > 1:
                rows = torch.arange(a, n * k, k, device=hidden.device)
                lp = (states[rows, t] @ head[options].T).float().log_softmax(-1)
                total[rows] += lp[:, options.index(token)]
            node = grammar.advance(node, token)
    return total.view(n, k)


@torch.no_grad()
def region_first(model, batch: dict[str, torch.Tensor], tok, grammar: OutputGrammar, directives: list[str],
                 thresholds: list[float], window: DigitWindow, prefix: PromptPrefix | None = None,
                 mean_digits: bool = False, pooled: tuple[int, ...] = ()) -> Generation:
    """The answer of :func:`greedy` inside ``window`` (the RGB image), unless a directive's
    exact answer (``directives[c]``, scored by :func:`answer_scores`) has probability at least
    ``thresholds[c]``; where several do, the one furthest above its threshold (by ratio).
    ``pooled``: directives decided together (the two turns): the most probable of them is
    scored with their summed probability, the others not at all.
    ``mean_digits``: the pixel's digits by :func:`_decode`'s posterior-mean rule.
    A directive answer's ``logprobs`` hold its whole-answer log-probability."""
    return region_first_mean([(model, batch, prefix)], tok, grammar, directives, thresholds, window, mean_digits,
                             pooled)


def region_first_mean(members: list[tuple], tok, grammar: OutputGrammar, directives: list[str],
                      thresholds: list[float], window: DigitWindow, mean_digits: bool = False,
                      pooled: tuple[int, ...] = ()) -> Generation:
    """:func:`region_first` decided by several models together (``members``: ``(model, batch,
    prefix)`` each, the same samples encoded for each model): a directive's probability is the
    members' mean, and the forward pixel the mean of the members' pixels (each decoded inside
    ``window``, rounded; a point inside the window, which is a box). With one member it is
    :func:`region_first` exactly; with several, a forward answer's ``logprobs`` are the members'
    mean per token."""
    states = [prefill(m, {k: v.to(m.device) for k, v in b.items()}, p) for m, b, p in members]
    logp = mean_logprob([answer_scores(m, s, tok, grammar, directives) for (m, _, _), s in zip(members, states)])
    scores = logp.clone()
    if pooled:
        group = list(pooled)
        side = torch.tensor(group, device=logp.device)[logp[:, group].argmax(-1)]
        scores[:, group] = float("-inf")
        scores[torch.arange(len(logp), device=logp.device), side] = torch.logsumexp(logp[:, group], -1)
    ratio = scores - torch.tensor(thresholds, device=logp.device).log()
    best = ratio.argmax(-1)
    pick = [int(c) if float(ratio[r, c]) >= 0 else None for r, c in enumerate(best.tolist())]
    forwards = [_decode(m, s, tok, grammar, 0, False, window, mean_digits) for (m, _, _), s in zip(members, states)]
    forward = forwards[0] if len(forwards) == 1 else _mean_pixels(forwards, tok)
    texts, tokens, logprobs = list(forward.texts), list(forward.tokens), list(forward.logprobs)
    ids = [tok(d, add_special_tokens=False)["input_ids"] for d in directives]
    for r, c in enumerate(pick):
        if c is not None:
            texts[r], tokens[r], logprobs[r] = directives[c], ids[c], [float(logp[r, c])]
    return Generation(texts, tokens, logprobs)


def mean_logprob(each: list[torch.Tensor]) -> torch.Tensor:
    """The log of the members' mean probability, from their log-probabilities (one member: its own)."""
    if len(each) == 1:
        return each[0]
    return torch.logsumexp(torch.stack(each), 0) - torch.log(torch.tensor(float(len(each))))


def _mean_pixels(forwards: list[Generation], tok) -> Generation:
    """Per sample, the pixel at the mean of the generations' pixel answers (``"XXX, YYY"``), its
    tokens, and the generations' mean log-probability per token."""
    texts, tokens, logprobs = [], [], []
    for r in range(len(forwards[0].texts)):
        uv = [parse_coordinate(g.texts[r]) for g in forwards]
        texts.append(format_coordinate([round(sum(c) / len(uv)) for c in zip(*uv)]))
        tokens.append(tok(texts[-1], add_special_tokens=False)["input_ids"])
        logprobs.append([sum(x) / len(forwards) for x in zip(*(g.logprobs[r] for g in forwards))])
    return Generation(texts, tokens, logprobs)
