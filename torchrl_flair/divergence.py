"""Batched KL estimators between two samples of states: k-NN (the reference's) and Gaussian KDE.

FLAIR decides between "explain the new demonstration as a mixture" and "train a new strategy" by
an estimate of KL(demonstration states ‖ policy states) (``FLAIR_REFERENCE.md`` §2.6, §4.2). The
authors computed it with the k-nearest-neighbour estimator of Wang, Kulkarni and Verdú (2009),
with ``scipy.spatial.cKDTree`` and the Chebyshev (L∞) metric, one pair of samples at a time.
:func:`knn_kl_divergence` is the same formula in batched torch; :func:`kde_kl_divergence` is a
Gaussian-KDE plug-in estimate for comparison (the reference has no KDE).

Both take ``p: [..., n, d]`` and ``q: [..., m, d]`` whose leading dims broadcast, and return the
estimate of KL(p‖q) for every batch element, shape ``[...]``. Neither is differentiable.

How :func:`knn_kl_divergence` is computed (exactly, not approximately): the points are cut into
tiles (128 points for ``d <= 8``, else 64); for a group of tile pairs all squared distances are
computed by two ops (a broadcast squared difference over the ``d`` coordinates, then its max or
sum) and at once reduced to *block minima*, the smallest distance from each query point to each
block of 16 candidates. The k nearest neighbours of a query point lie in the k blocks with the
smallest minima, and those lie in the k tiles with the smallest minima, so a vectorised
tournament on exact (value, index) keys picks k tiles, then k blocks, whose 16·k distances are
recomputed; the k-th smallest of those is the k-th neighbour distance. For the within-sample
distances of ``p`` each tile pair is computed once and used in both directions. No full
distance matrix is ever held, and no per-row sort runs (``topk`` over all candidates is what
makes the obvious ``cdist`` + ``topk`` version slow).

Pruning (exact) for the distances from ``p`` to ``q`` when ``d <= 6``, ``m >= 2560`` and
``n >= 2560`` (where it measured faster; below, the brute force above is as fast): the points
of ``p`` and of ``q`` are sorted along the coordinate of largest spread of ``p``; a pilot
computes one query in 32 exactly; then each tile of queries is compared only with a *window*
of consecutive candidate tiles, wide enough to hold every candidate within 1.25 times the
pilot's distance of 90 % of the tile's queries, along that coordinate. A query's k-th distance
within its window is exact when it is no larger than the squared coordinate gap to the nearest
candidate left out (every candidate left out is at least that far, also after float rounding,
which is monotone). The queries that fail this test are compacted into new tiles and
recomputed with windows that hold every candidate within their (upper-bound) result, which is
exact by construction; the test is repeated anyway, and a query that failed it again would be
computed with no window. The result is bitwise the brute force's (the same ops compute the
same distances; only whether a far tile is looked at changes). Extra memory: sorted copies of
both samples (the size of the inputs), the pilot's and the retried queries' results, and the
block minima of one pass as for the brute force. At n = m = 3000, d = 4 the ``p``-to-``q``
part measured 1.2-1.3x faster (Gaussians, mixture-search states), 2.1x at d = 1, 1.0x at
n = m = 1500 (where it is not used).

``knn_self_distances(p, k, metric)`` returns the within-``p`` distances (``rho``) alone, for a
``p`` scored against many ``q`` in turn (``knn_kl_divergence(..., self_distances=rho)``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Literal

import torch
from torch import Tensor

__all__ = ["kde_kl_divergence", "knn_kl_divergence", "knn_self_distances"]

Metric = Literal["chebyshev", "euclidean"]

# Tiling constants of the k-NN kernel (see the module docstring).
_TILE = 64  # points per tile
_BIG_TILE_MAX_D = 8  # up to this d, tiles of 2 * _TILE points (fewer, larger ops)
_BLOCK = 16  # candidates per block (the points of one tile, strided by tile / 16)
_TILE_FLOATS = 1 << 18  # d x pairs computed by one op (1 MiB in float32: stays in L2)
_SELECT_TILES = 32  # query tiles per selection step ...
_SELECT_KEYS = 1 << 20  # ... fewer if their int64 keys would pass this count (8 MiB)
_RECOMPUTE_FLOATS = 1 << 16  # d x candidates recomputed by one op
_BLOCK_MINIMA = 1 << 24  # block minima held at once by default (64 MiB in float32)
_KDE_FLOATS = 1 << 22  # kernel values held at once by default (16 MiB in float32)

# 1-D windows for the p-to-q distances (see the module docstring). Where they are used was
# chosen by measurement (one p against 8-10 q of Gaussian states, one thread, speed-up of the
# p-to-q part): n = m = 1500, d = 4: 0.97x; 2048: 0.93x; 2560: 1.11x; 3000: 2.1x (d = 1),
# 1.4x (d = 2), 1.2x (d = 3, 4), 1.1x (d = 6), 1.0x (d = 8); 4000, d = 4: 1.4x
_WINDOW_MAX_D = 6  # the windowed search is used up to this d ...
_WINDOW_MIN_M = 2560  # ... from this many candidates ...
_WINDOW_MIN_N = 2560  # ... and this many query points
_WINDOW_SCALE = 1.25  # windows cover x +- scale * (estimated k-th neighbour distance) ...
_WINDOW_QUANTILE = 0.9  # ... for this central fraction of the queries of a tile
_WINDOW_PILOT = 32  # one query in this many is computed exactly first, to size the windows

_CLIP = 1e-30  # the reference clips neighbour distances at 1e-30 before the log

if hasattr(torch._C, "_nn") and hasattr(torch._C._nn, "mse_loss"):
    _mse_loss = torch._C._nn.mse_loss  # fused (a - b)**2 with broadcasting; 0 = no reduction

    def _sq_diff(a: Tensor, b: Tensor, out: Tensor) -> Tensor:
        return _mse_loss(a, b, 0, out=out)

else:  # pragma: no cover - the binding exists in every torch 2.x; keep a plain fallback

    def _sq_diff(a: Tensor, b: Tensor, out: Tensor) -> Tensor:
        torch.sub(a, b, out=out)
        return out.square_()


# --------------------------------------------------------------------------------------------
# input handling


def _check_samples(
    p: Tensor, q: Tensor, dtype: torch.dtype | None, fn: str
) -> tuple[Tensor, Tensor, torch.Size, torch.dtype]:
    """Validates ``p``/``q``; returns them in the compute dtype (``dtype``, default float32),
    the broadcast batch shape and the output dtype (``dtype``, default: the inputs' dtype if it
    is float32/float64, else float32)."""
    for name, x in (("p", p), ("q", q)):
        if not isinstance(x, Tensor):
            raise ValueError(f"{fn}: {name} must be a torch.Tensor, got {type(x).__name__}")
        if x.dim() < 2:
            raise ValueError(
                f"{fn}: {name} must have shape [..., points, d] (at least 2 dims), "
                f"got shape {tuple(x.shape)}"
            )
        if x.is_complex() or not (x.is_floating_point() or x.dtype in _INT_DTYPES):
            raise ValueError(f"{fn}: {name} must be a real tensor, got dtype {x.dtype}")
        if x.shape[-1] < 1:
            raise ValueError(f"{fn}: {name} has no coordinates (d = 0)")
    if p.shape[-1] != q.shape[-1]:
        raise ValueError(
            f"{fn}: p and q must have the same number of coordinates d, got p d={p.shape[-1]} "
            f"and q d={q.shape[-1]}"
        )
    if dtype not in (None, torch.float32, torch.float64):
        raise ValueError(f"{fn}: dtype must be None, torch.float32 or torch.float64, got {dtype}")
    given = torch.promote_types(p.dtype, q.dtype)
    out_dtype = dtype or (given if given in (torch.float32, torch.float64) else torch.float32)
    dtype = dtype or torch.float32
    try:
        batch = torch.broadcast_shapes(p.shape[:-2], q.shape[:-2])
    except RuntimeError:
        raise ValueError(
            f"{fn}: the batch dims of p {tuple(p.shape[:-2])} and q {tuple(q.shape[:-2])} "
            "do not broadcast"
        ) from None
    p, q = _unexpand(p).to(dtype), _unexpand(q).to(dtype)
    for name, x in (("p", p), ("q", q)):
        if not bool(torch.isfinite(x).all()):
            raise ValueError(f"{fn}: {name} contains NaN or infinite values")
    return p, q, batch, out_dtype


_INT_DTYPES = (torch.int8, torch.int16, torch.int32, torch.int64, torch.uint8)


def _unexpand_index(x: Tensor) -> tuple[slice, ...]:
    """The index that collapses the batch dims of ``x [..., s, d]`` that are broadcast views
    (stride 0) to size 1."""
    return tuple(
        slice(0, 1) if (size > 1 and stride == 0) else slice(None)
        for size, stride in zip(x.shape[:-2], x.stride()[:-2])
    )


def _unexpand(x: Tensor) -> Tensor:
    """Collapses batch dims that are broadcast views (stride 0) to size 1, so shared samples are
    processed once (e.g. one demonstration ``expand``-ed against many rollouts)."""
    index = _unexpand_index(x)
    return x[index] if index else x


def _flat_index(shape: torch.Size, batch: torch.Size) -> Tensor:
    """For each element of ``batch`` (flattened), the flat index of the element of a tensor with
    batch shape ``shape`` that broadcasts to it."""
    pad = (1,) * (len(batch) - len(shape)) + tuple(shape)
    count = math.prod(pad)
    return torch.arange(count).view(pad).expand(batch).reshape(-1)


def _pairs(p: Tensor, q: Tensor, batch: torch.Size) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    """Distinct (p, q) pairs to compute: ``(p_index, pq_p, pq_q, inverse)`` where ``p_index`` maps
    each output element to its p sample and ``inverse`` to its distinct pair."""
    pi = _flat_index(p.shape[:-2], batch)
    qi = _flat_index(q.shape[:-2], batch)
    key = pi * max(1, math.prod(q.shape[:-2])) + qi
    uniq, inverse = torch.unique(key, return_inverse=True)
    nq = max(1, math.prod(q.shape[:-2]))
    return pi, uniq // nq, uniq % nq, inverse


def _check_count(fn: str, name: str, value: object, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise ValueError(f"{fn}: {name} must be an int >= {minimum}, got {value!r}")
    return value


def _pow2_scale(x: Tensor) -> Tensor:
    """Per batch element of ``x [B, s, d]``, a power of two bringing max |x| into [0.5, 1).

    Multiplying by it is exact in binary floating point and the estimators are scale
    invariant; it keeps float32 squared distances away from overflow and underflow.
    """
    big = x.abs().amax((-2, -1)).double()
    exponent = torch.frexp(big).exponent.where(big > 0, torch.zeros((), dtype=torch.int32))
    return torch.ldexp(torch.ones_like(big), -exponent.double()).to(x.dtype)


# --------------------------------------------------------------------------------------------
# vectorised selection of the K smallest values along dim 0


def _merge(a: Sequence[Tensor], b: Sequence[Tensor], k: int) -> list[Tensor]:
    """Merges two sorted lists of ranks (each rank a ``[h, ...]`` tensor) into their ``k``
    smallest: rank r of the result is ``min(a_r, b_r, max(a_i, b_{r-i}) for 0 < i < r)``."""
    out = []
    for r in range(1, min(len(a) + len(b), k) + 1):
        singles = [x[r - 1] for x in (a, b) if r <= len(x)]
        pairs = [(a[i - 1], b[r - i - 1]) for i in range(1, r) if i <= len(a) and r - i <= len(b)]
        if pairs:
            acc = torch.maximum(*pairs[0])
            for x, y in pairs[1:]:
                torch.minimum(acc, torch.maximum(x, y), out=acc)
            for x in singles:
                torch.minimum(acc, x, out=acc)
        elif len(singles) == 2:
            acc = torch.minimum(*singles)
        else:
            acc = singles[0]
        out.append(acc)
    return out


def _smallest(x: Tensor, k: int) -> Tensor:
    """The ``k`` smallest entries of ``x`` along dim 0, ascending: ``[k, ...]``.

    A merge tournament of element-wise min/max ops (no per-row sorting), so it is fast for many
    columns; works for floats and for int64 keys. Needs ``x.shape[0] >= k``.
    """
    lists: list[Tensor] = [x]
    pending: list[list[Tensor]] = []
    while lists[0].shape[0] > 1:
        h = lists[0].shape[0]
        if h % 2:
            pending.append([t[h - 1 : h] for t in lists])
            lists = [t[: h - 1] for t in lists]
            h -= 1
        lists = _merge([t[: h // 2] for t in lists], [t[h // 2 :] for t in lists], k)
    for extra in pending:
        lists = _merge(lists, extra, k)
    return torch.cat(lists, 0) if len(lists) > 1 else lists[0]


def _smallest_index(values: Tensor, k: int, scratch: Tensor | None = None) -> Tensor:
    """Indices along dim 1 of the ``k`` smallest of ``values [c, S, T]``, ties broken by index:
    ``[k, c, T]``. Float32 values go through exact int64 (value bits, index) keys (built in
    ``scratch``, an int64 buffer of at least ``c * S * T``, when given) and :func:`_smallest`;
    float64 through ``topk``."""
    c, s, t = values.shape
    if s == 1:  # (k == 1) the only index; _smallest would return the scratch keys themselves
        return torch.zeros((1, c, t), dtype=torch.int64)
    if values.dtype == torch.float32:  # non-negative floats order like their bit patterns
        if scratch is None:
            scratch = torch.empty(s * c * t, dtype=torch.int64)
        keys = scratch[: s * c * t].view(s, c, t)
        keys.copy_(values.view(torch.int32).transpose(0, 1))
        torch.bitwise_left_shift(keys, 32, out=keys)
        keys |= torch.arange(s, dtype=torch.int64)[:, None, None]
        best = _smallest(keys.view(s, c * t), k)
        best &= 0xFFFFFFFF
        return best.view(k, c, t)
    return values.topk(k, 1, largest=False).indices.transpose(0, 1)


# --------------------------------------------------------------------------------------------
# k-th nearest-neighbour distances


def _tile_size(d: int) -> int:
    """Points per tile: bigger tiles (fewer, larger ops) pay off while ``d`` is small."""
    return 2 * _TILE if d <= _BIG_TILE_MAX_D else _TILE


def _tiles(z: Tensor, tiles: int, size: int) -> tuple[Tensor, Tensor]:
    """Pads ``z [B, s, d]`` with +inf points to ``tiles * size`` points; returns the padded
    points ``[B, tiles * size, d]`` and the coordinate-major tiles ``[B, tiles, d, size]``."""
    b, s, d = z.shape
    padded = z.new_full((b, tiles * size, d), math.inf)
    padded[:, :s] = z
    return padded, padded.view(b, tiles, size, d).transpose(2, 3).contiguous()


def _kth_sq_dists(
    x: Tensor,
    y: Tensor,
    xi: Tensor,
    yi: Tensor,
    k: int,
    *,
    self_pairs: bool,
    metric: Metric,
    chunk_rows: int,
    windows: Tensor | None = None,
) -> Tensor:
    """``out[j, i]`` = k-th smallest squared distance from ``x[xi[j], i]`` to the points of
    ``y[yi[j]]`` (with ``self_pairs``, ``x is y``, ``xi == yi`` and the point itself is skipped).

    Squared distances: Chebyshev = max over coordinates of the squared differences, Euclidean =
    their sum. ``x: [Bx, n, d]``, ``y: [By, m, d]`` (finite), returns ``[len(xi), n]``.

    ``windows`` (not with ``self_pairs``): ``[len(xi), query tiles, 2]``, the range of candidate
    tiles ``[lo, hi)`` each query tile of pair ``j`` is compared with (all others count as +inf);
    the result is then the k-th smallest over the window, exact whenever the window holds the k
    nearest (see :func:`_kth_sq_dists_windowed`).
    """
    n, d = x.shape[1], x.shape[2]
    m = y.shape[1]
    dt = x.dtype
    T, L = _tile_size(d), _BLOCK
    G = T // L
    n_j = max(-(-m // T), k)  # at least k tiles (padding tiles hold +inf points)
    n_i = n_j if self_pairs else -(-n // T)
    xp, xt = _tiles(x, n_i, T)
    yp, yt = (xp, xt) if self_pairs else _tiles(y, n_j, T)
    n_b = n_j * G  # blocks per query point
    reduce = torch.amax if metric == "chebyshev" else torch.sum

    # per-op scratch buffers (views cached by group size)
    jc = min(n_j, max(1, _TILE_FLOATS // (d * T * T)))
    buf_d = torch.empty(jc * d * T * T, dtype=dt)
    buf_a = torch.empty(jc * T * T, dtype=dt)
    buf_b = torch.empty(jc * T * T, dtype=dt)
    views: dict[int, tuple[Tensor, ...]] = {}

    def scratch(g: int) -> tuple[Tensor, ...]:
        v = views.get(g)
        if v is None:
            v = views[g] = (
                buf_d[: g * d * T * T].view(g, d, T, T),
                buf_a[: g * T * T].view(g, T, T),
                buf_a[: g * T * T].view(g, L, G, T),
                buf_b[: g * T * T].view(g, T, T),
                buf_b[: g * T * T].view(g, L, G, T),
            )
        return v

    xv = xt[:, :, :, None, :]  # [Bx, n_i, d, 1, R]: query points along the inner dim
    yv = yt[..., None]  # [By, n_j, d, C, 1]
    # block-major, coordinate-major candidates for the exact recomputation: [d, By * n_b, L];
    # block J*G + g of a candidate set holds its points J*T + g + G*l, l < L
    yd = yp.view(yp.shape[0], n_j, L, G, d).permute(4, 0, 1, 3, 2).reshape(d, -1, L)
    xq = xt.view(-1, d, T)  # [Bx * n_i, d, T]

    out = torch.empty(len(xi), n_i * T, dtype=dt)
    rows_per_pass = max(T, chunk_rows)
    symmetric = self_pairs and rows_per_pass >= n_i * T
    if symmetric:
        per_pass = max(1, rows_per_pass // (n_i * T))
        passes = [
            (list(range(s, min(s + per_pass, len(xi)))), 0, n_i)
            for s in range(0, len(xi), per_pass)
        ]
    else:
        tiles_per_pass = max(1, rows_per_pass // T)
        passes = [
            ([j], s, min(s + tiles_per_pass, n_i))
            for j in range(len(xi))
            for s in range(0, n_i, tiles_per_pass)
        ]
    xi_l, yi_l = xi.tolist(), yi.tolist()
    lane = torch.arange(L)
    win = windows.tolist() if windows is not None else None

    def run(bm_j: Tensor, yv_b: Tensor, x_tile: Tensor, i: int, i0: int, j0: int, j1: int):
        """Block minima of query tile ``i`` against candidate tiles ``j0 .. j1 - 1``."""
        bm_row = bm_j[i - i0].view(n_j, G, T)
        for a in range(j0, j1, jc):
            b = min(j1, a + jc)
            sq, dist, dist4, _, _ = scratch(b - a)
            _sq_diff(yv_b[a:b], x_tile, out=sq)  # [g, d, C, R]
            reduce(sq, 1, out=dist)  # [g, C, R]
            if self_pairs and a <= i < b:
                dist[i - a].diagonal().fill_(math.inf)
            torch.amin(dist4, 1, out=bm_row[a:b])
            if symmetric:  # the same tiles seen from the candidate side
                lo = max(a, i + 1)
                if b > lo:
                    _, _, _, dist_t, dist_t4 = scratch(b - lo)
                    dist_t.copy_(dist[lo - a :].transpose(1, 2))
                    torch.amin(dist_t4, 1, out=bm_j[lo:b, i * G : (i + 1) * G])

    sel = max(1, min(_SELECT_TILES, _SELECT_KEYS // (n_j * T)))  # query tiles per selection
    sub = max(1, _RECOMPUTE_FLOATS // (d * k * L * T))  # query tiles per recomputation op
    buf_c = torch.empty(k * sel * T * L, dtype=dt)
    buf_p = torch.empty(d * k * sub * T * L, dtype=dt)
    buf_s = torch.empty(d * k * sub * T * L, dtype=dt)
    buf_q = torch.empty(d * sub * T * L, dtype=dt)
    # selection scratch, and the block minima of the largest pass, allocated once (fresh memory
    # costs page faults on every pass otherwise)
    buf_tm = torch.empty(sel * n_j * T, dtype=dt)
    buf_g = torch.empty(sel * k * G * T, dtype=dt)
    buf_k = torch.empty(sel * max(n_j, k * G) * T, dtype=torch.int64)
    buf_bm = torch.empty(max(len(ps) * (e - s) for ps, s, e in passes) * n_b * T, dtype=dt)
    for pairs, i0, i1 in passes:
        n_rt = i1 - i0
        bm = buf_bm[: len(pairs) * n_rt * n_b * T].view(len(pairs), n_rt, n_b, T)
        if win is not None:  # tiles outside a window are never computed: +inf, never selected
            bm.fill_(math.inf)
        for slot, j in enumerate(pairs):
            bm_j, yv_b, bx = bm[slot], yv[yi_l[j]], xi_l[j]
            for i in range(i0, i1):
                lo, hi = (i if symmetric else 0, n_j) if win is None else win[j][i]
                run(bm_j, yv_b, xv[bx, i], i, i0, lo, hi)
        # select the k best blocks of every query point, recompute them, take the k-th value
        flat = bm.view(-1, n_b, T)
        tile_pair = torch.tensor(pairs).repeat_interleave(n_rt)
        tile_i = torch.arange(i0, i1).repeat(len(pairs))
        for c0 in range(0, flat.shape[0], sel):
            c1 = min(c0 + sel, flat.shape[0])
            ct, cn = c1 - c0, (c1 - c0) * T
            # two levels: the k best tiles by tile minimum hold the k best blocks (exact)
            chunk = flat[c0:c1].view(ct, n_j, G, T)
            tile_min = torch.amin(chunk, 2, out=buf_tm[: ct * n_j * T].view(ct, n_j, T))
            top_tile = _smallest_index(tile_min, k, buf_k)  # [k, ct, T]
            index = top_tile.permute(1, 0, 2)[:, :, None, :].expand(ct, k, G, T)
            blocks = torch.gather(chunk, 1, index, out=buf_g[: ct * k * G * T].view(ct, k, G, T))
            in_tile = _smallest_index(blocks.view(ct, k * G, T), k, buf_k)
            best = torch.gather(top_tile, 0, in_tile // G) * G + in_tile % G  # [k, ct, T]
            pair = tile_pair[c0:c1]
            row_tile = xi[pair] * n_i + tile_i[c0:c1]  # into xq
            gid = best + (yi[pair] * n_b)[None, :, None]  # into yd
            cand = buf_c[: k * cn * L].view(k, cn * L)
            for s0 in range(0, ct, sub):
                s1 = min(ct, s0 + sub)
                ns = (s1 - s0) * T
                pts = buf_p[: d * k * ns * L]
                torch.index_select(yd, 1, gid[:, s0:s1].reshape(-1), out=pts.view(d, k * ns, L))
                pts = pts.view(d, k, ns * L)
                qry = buf_q[: d * ns * L].view(d, 1, ns, L)
                qry.copy_(xq[row_tile[s0:s1]].permute(1, 0, 2).reshape(d, 1, ns, 1).expand_as(qry))
                sq = _sq_diff(pts, qry.view(d, 1, ns * L), out=buf_s[: d * k * ns * L].view_as(pts))
                reduce(sq, 0, out=cand[:, s0 * T * L : s1 * T * L])
            cand3 = cand.view(k, ct, T, L)
            if self_pairs:  # the query point itself is a candidate of its own block
                own = tile_i[c0:c1, None] * T + torch.arange(T)
                own_block = (own // T) * G + own % G
                own_lane = (own % T) // G
                hit = (best == own_block).unsqueeze(-1) & (lane == own_lane[..., None])
                cand3.masked_fill_(hit, math.inf)
            kth = _smallest(cand3.permute(0, 3, 1, 2).reshape(k * L, cn), k)[k - 1]
            out.view(-1, n_i, T)[pair, tile_i[c0:c1]] = kth.view(ct, T)
    return out[:, :n]


def _tile_windows(lower: Tensor, upper: Tensor, ya: Tensor, tile: int) -> Tensor:
    """``[P, query tiles, 2]``: the range ``[lo, hi)`` of candidate tiles that holds every
    candidate with a coordinate in ``[lower, upper]`` (``[P, query tiles]``), for candidates
    sorted along that coordinate, ``ya [P, m]``; tile ``t`` holds the sorted candidates
    ``[t * tile, (t + 1) * tile)``. At least one tile."""
    m = ya.shape[1]
    n_j = -(-m // tile)
    first = ya[:, ::tile].contiguous()  # [P, n_j]: the smallest coordinate of each tile
    last = ya[:, torch.arange(n_j).mul_(tile).add_(tile - 1).clamp_(max=m - 1)].contiguous()
    lo = torch.searchsorted(last, lower.contiguous())  # the first tile reaching `lower`
    hi = torch.searchsorted(first, upper.contiguous(), right=True)  # tiles starting <= `upper`
    lo = torch.minimum(lo, hi - 1).clamp_(0, n_j - 1)
    return torch.stack([lo, torch.maximum(hi, lo + 1)], -1)


def _window_gaps(xa: Tensor, ya: Tensor, windows: Tensor, tile: int) -> Tensor:
    """``[P, n]``: the squared coordinate gap from each sorted query ``xa [P, n]`` to the nearest
    candidate outside its tile's window (+inf on a side where the window reaches the end).

    Computed by the kernel's own ops, so every candidate outside has a squared distance ``>=``
    the gap: rounding is monotone, and a max or a sum of squares is ``>=`` each of them.
    """
    p, n = xa.shape
    m = ya.shape[1]
    lo = windows[..., 0].repeat_interleave(tile, 1)[:, :n]
    hi = windows[..., 1].repeat_interleave(tile, 1)[:, :n]
    padded = torch.cat([ya.new_full((p, 1), -math.inf), ya, ya.new_full((p, 1), math.inf)], 1)
    left = padded.gather(1, lo * tile)  # candidate lo * tile - 1, or -inf
    right = padded.gather(1, (hi * tile).clamp_(max=m) + 1)  # candidate hi * tile, or +inf
    gap = _sq_diff(left, xa, out=torch.empty_like(xa))
    return torch.minimum(gap, _sq_diff(right, xa, out=torch.empty_like(xa)), out=gap)


def _per_tile(v: Tensor, tile: int) -> Tensor:
    """``[P, s]`` -> ``[P, ceil(s / tile), tile]``, the last tile padded with its last value."""
    pad = -v.shape[1] % tile
    if pad:
        v = torch.cat([v, v[:, -1:].expand(-1, pad)], 1)
    return v.view(v.shape[0], -1, tile)


def _kth_sq_dists_windowed(
    x: Tensor,
    y: Tensor,
    xi: Tensor,
    k: int,
    *,
    metric: Metric,
    chunk_rows: int,
) -> Tensor:
    """The values of ``_kth_sq_dists(x, y, xi, arange(P), k, self_pairs=False)`` for one
    candidate set per pair, ``y [P, m, d]``, computed with 1-D windows.

    The queries of every ``x`` sample, and the candidates of every pair, are sorted along the
    coordinate of largest spread of the ``x`` sample. A pilot computes every
    ``_WINDOW_PILOT``-th query exactly; its distance ``e`` is the guess for the queries that
    follow it. Each query tile is then compared only with the candidate tiles of a window that
    holds every candidate within ``_WINDOW_SCALE * e`` of the central ``_WINDOW_QUANTILE`` of
    the tile's queries, in that coordinate. A query's result is exact when it is ``<=`` the
    squared coordinate gap to the nearest candidate outside the window
    (:func:`_window_gaps`): every candidate outside is at least that far. The others are
    recomputed, compacted into new tiles, with windows that hold every candidate within
    ``sqrt(result)`` of them (their results are upper bounds, so this is exact by
    construction; the gap test is repeated anyway, and a query that failed it again would be
    recomputed without windows).
    """
    n, d = x.shape[1], x.shape[2]
    pairs, m = y.shape[0], y.shape[1]
    tile = _tile_size(d)
    coord = (x.amax(1) - x.amin(1)).argmax(-1)  # [Bx]: the coordinate of largest spread
    xa_all = x.gather(2, coord.view(-1, 1, 1).expand(-1, n, 1)).squeeze(-1)  # [Bx, n]
    order = xa_all.argsort(1)
    xs = x.gather(1, order[..., None].expand(-1, -1, d))  # sorted queries of every x sample
    xa = xa_all.gather(1, order)[xi]  # [P, n]: their sorted coordinates, per pair
    ya = y.gather(2, coord[xi].view(-1, 1, 1).expand(-1, m, 1)).squeeze(-1)  # [P, m]
    ya, y_order = ya.sort(1)
    ys = y.gather(1, y_order[..., None].expand(-1, -1, d))  # sorted candidates of every pair
    ya64 = ya.double()
    own = torch.arange(pairs)

    # the pilot: exact k-th distances of every _WINDOW_PILOT-th query (in sorted order)
    pilot = torch.arange(0, n, _WINDOW_PILOT)
    nu = _kth_sq_dists(
        xs[:, pilot].contiguous(),
        ys,
        xi,
        own,
        k,
        self_pairs=False,
        metric=metric,
        chunk_rows=chunk_rows,
    )[:, : len(pilot)]
    estimate = nu.sqrt_().repeat_interleave(_WINDOW_PILOT, 1)[:, :n]  # [P, n]
    # round 1: windows from the estimate
    reach = estimate.double().mul_(_WINDOW_SCALE)
    rank = max(1, min(tile, round(tile * (1.0 - _WINDOW_QUANTILE))))
    lower = _per_tile(xa.double() - reach, tile).kthvalue(rank, -1).values
    upper = _per_tile(xa.double() + reach, tile).kthvalue(tile + 1 - rank, -1).values
    windows = _tile_windows(lower, upper, ya64, tile)
    out = _kth_sq_dists(
        xs, ys, xi, own, k, self_pairs=False, metric=metric, chunk_rows=chunk_rows, windows=windows
    )[:, :n]
    bad = out > _window_gaps(xa, ya, windows, tile)
    # round 2: the failed queries, with windows from their results; then, should any still
    # fail, a last round without windows
    for last_round in (False, True):
        count = bad.sum(1)
        width = int(count.max()) if pairs else 0
        if width == 0:
            break
        which = count.nonzero().squeeze(1)  # the pairs with failures
        position = torch.arange(n).expand(len(which), n)
        idx = torch.where(bad[which], position, n + position).argsort(1)[:, :width]
        real = torch.arange(width) < count[which, None]  # the others repeat a failed query
        idx = torch.where(real, idx, idx[:, :1])
        xr = xs[xi[which]].gather(1, idx[..., None].expand(-1, -1, d))
        windows = None
        if not last_round:
            xar = xa[which].gather(1, idx)
            r = out[which].gather(1, idx).double().sqrt_().mul_(1 + 1e-6).add_(1e-30)
            lower = _per_tile(xar.double() - r, tile).amin(-1)
            upper = _per_tile(xar.double() + r, tile).amax(-1)
            windows = _tile_windows(lower, upper, ya64[which], tile)
        res = _kth_sq_dists(
            xr,
            ys,
            own[: len(which)],
            which,
            k,
            self_pairs=False,
            metric=metric,
            chunk_rows=chunk_rows,
            windows=windows,
        )[:, :width]
        slot = torch.where(real, idx, n)  # the repeats go to a spare column
        merged = torch.cat([out[which], out.new_empty(len(which), 1)], 1)
        out[which] = merged.scatter_(1, slot, res)[:, :n]
        if last_round:
            break
        still = res > _window_gaps(xar, ya[which], windows, tile)
        bad = torch.zeros_like(bad)
        flags = torch.zeros(len(which), n + 1, dtype=torch.bool).scatter_(1, slot, still & real)
        bad[which] = flags[:, :n]
    return torch.empty_like(out).scatter_(1, order[xi], out)  # back to the queries' order


# --------------------------------------------------------------------------------------------
# public estimators


def _check_knn_args(fn: str, k: object, metric: object, chunk_size: object):
    k = _check_count(fn, "k", k, 1)
    if metric not in ("chebyshev", "euclidean"):
        raise ValueError(f"{fn}: metric must be 'chebyshev' or 'euclidean', got {metric!r}")
    if chunk_size is not None:
        chunk_size = _check_count(fn, "chunk_size", chunk_size, 1)
    return k, chunk_size


def _chunk_rows(chunk_size: int | None, m: int, k: int, d: int) -> int:
    """Query points per pass of :func:`_kth_sq_dists` against ``m`` candidates: ``chunk_size``,
    or as many as keep ``_BLOCK_MINIMA`` block minima."""
    tile = _tile_size(d)
    n_b = max(-(-m // tile), k) * (tile // _BLOCK)
    return chunk_size if chunk_size is not None else max(tile, _BLOCK_MINIMA // n_b)


def _self_sq_dists(pf: Tensor, k: int, metric: Metric, rows: int) -> Tensor:
    """``[B, n]``: k-th smallest squared distance from each point of ``pf [B, n, d]`` to the other
    points of its sample (``pf`` already scaled and contiguous)."""
    own = torch.arange(pf.shape[0])
    return _kth_sq_dists(pf, pf, own, own, k, self_pairs=True, metric=metric, chunk_rows=rows)


def _check_self_distances(fn: str, rho: object, p: Tensor) -> None:
    if not isinstance(rho, Tensor):
        raise ValueError(f"{fn}: self_distances must be a torch.Tensor, got {type(rho).__name__}")
    if tuple(rho.shape) != tuple(p.shape[:-1]):
        raise ValueError(
            f"{fn}: self_distances must have p's shape without its last dim, "
            f"{tuple(p.shape[:-1])}, got {tuple(rho.shape)} (compute it with "
            "knn_self_distances(p, k, metric))"
        )
    if not rho.is_floating_point():
        raise ValueError(f"{fn}: self_distances must be a float tensor, got dtype {rho.dtype}")
    if not bool(((rho >= 0) & torch.isfinite(rho)).all()):
        raise ValueError(f"{fn}: self_distances contains NaN, infinite or negative values")


@torch.no_grad()
def knn_self_distances(
    p: Tensor,
    k: int = 3,
    metric: Metric = "chebyshev",
    *,
    chunk_size: int | None = None,
    dtype: torch.dtype | None = None,
) -> Tensor:
    """Distance from every point of ``p`` to its k-th nearest *other* point of the same sample:
    the ``rho`` of :func:`knn_kl_divergence`, to compute once and pass as its
    ``self_distances`` when the same ``p`` is scored against many ``q`` (the mixture search
    scores one demonstration every round).

    The values are exactly the ones :func:`knn_kl_divergence` computes inside (same kernel,
    same rounding), so ``knn_kl_divergence(p, q, k, metric, self_distances=rho)`` returns
    bitwise the same estimate as without it, for the same ``k``, ``metric`` and ``dtype``.
    Not clipped (the estimator clips at ``1e-30`` itself).

    Args:
        p: samples ``[..., n, d]`` (``n > k``).
        k: which neighbour. Default ``3``.
        metric: ``"chebyshev"`` (default) or ``"euclidean"``.

    Keyword Args:
        chunk_size: as in :func:`knn_kl_divergence`; does not change the result.
        dtype: compute and output dtype as in :func:`knn_kl_divergence` (default: compute in
            float32, return in p's float dtype).

    Returns:
        ``[..., n]``, p's shape without its last dim.

    Raises:
        ValueError: on a bad ``p`` (shape, NaN/inf, ``n <= k``), ``k``, ``metric``,
            ``chunk_size`` or ``dtype``.

    Examples:
        >>> import torch
        >>> from torchrl_flair.divergence import knn_kl_divergence, knn_self_distances
        >>> g = torch.Generator().manual_seed(0)
        >>> demo = torch.randn(2000, 2, generator=g)
        >>> rollouts = torch.randn(8, 1500, 2, generator=g)
        >>> rho = knn_self_distances(demo)  # once
        >>> rho.shape
        torch.Size([2000])
        >>> torch.equal(knn_kl_divergence(demo, rollouts, self_distances=rho),
        ...             knn_kl_divergence(demo, rollouts))
        True
    """
    fn = "knn_self_distances"
    k, chunk_size = _check_knn_args(fn, k, metric, chunk_size)
    shape = p.shape[:-1] if isinstance(p, Tensor) else None
    pu, _, _, out_dtype = _check_samples(p, p, dtype, fn)
    n, d = pu.shape[-2], pu.shape[-1]
    if n <= k:
        raise ValueError(f"{fn}: p needs more than k={k} points, got n={n}")
    pf = pu.reshape(-1, n, d).cpu()
    scale = _pow2_scale(pf)
    pf = (pf * scale[:, None, None]).contiguous()
    rho = _self_sq_dists(pf, k, metric, _chunk_rows(chunk_size, n, k, d)).sqrt_()
    rho /= scale[:, None]  # back to p's units (exact: a power of two)
    rho = rho.view(pu.shape[:-1]).expand(shape)
    return rho.to(device=p.device, dtype=out_dtype)


@torch.no_grad()
def knn_kl_divergence(
    p: Tensor,
    q: Tensor,
    k: int = 3,
    metric: Metric = "chebyshev",
    *,
    chunk_size: int | None = None,
    jitter: float = 0.0,
    generator: torch.Generator | None = None,
    dtype: torch.dtype | None = None,
    self_distances: Tensor | None = None,
) -> Tensor:
    r"""k-nearest-neighbour estimate of KL(p‖q) from samples, exactly as the FLAIR authors did.

    The Wang–Kulkarni–Verdú (2009) estimator, as coded in the reference's ``kldiv``
    (``FLAIR_REFERENCE.md`` §2.6):

    .. math::

        \widehat{KL}(p\|q) = \log m - \log(n-1)
            + \frac{d}{n}\sum_{i=1}^{n}\left(\log \nu_k(x_i) - \log \rho_k(x_i)\right)

    where :math:`\rho_k(x_i)` is the distance from :math:`x_i` to its k-th nearest neighbour
    among the other points of ``p`` and :math:`\nu_k(x_i)` the distance to its k-th nearest
    neighbour in ``q``, both clipped below at ``1e-30``. Distances are Chebyshev (L∞) by default,
    as in the reference (``cKDTree(..., p=inf)``). The result equals a ``scipy.spatial.cKDTree``
    implementation of the same formula to ~1e-7 in float32 and ~1e-14 in float64
    (``tests/test_divergence.py``).

    The estimator is consistent but biased at finite sample sizes, mostly **low** for large KL
    (measured over 5 seeds, n = m = 3000, k = 3, Chebyshev, d = 4: a true KL of 0.5 estimates
    as 0.40–0.46, a true KL of 2.0 as 1.58–1.68; more tables in ``docs/concepts/divergence.md``).
    It can be slightly negative.

    Ties and duplicates: the computation is deterministic; exact duplicates give zero distances
    that are clipped to ``1e-30`` (``log = -69``), so ``k`` or more copies of a point make the
    estimate very large (in ``p``) or very negative (in ``q``), as in the reference. The
    reference adds ``1e-10 * U[0, 1)`` to ``p``; pass ``jitter=1e-10`` (with a ``generator``
    for reproducibility, and ``dtype=torch.float64`` — in float32 such noise is below the
    resolution of any value above ~1e-3 and changes nothing) to do the same.

    Memory: no ``n x m`` matrix is formed. A pass holds the block minima of ``chunk_size``
    query points, ``4 * chunk_size * ceil(m / 16)`` bytes in float32 (``m`` rounded up to a
    whole tile), plus a few MiB of scratch (growing with ``k``) and copies of the inputs (two
    more, sorted, on the pruned path), whatever the batch size. Time is
    ``O(B * (n^2 / 2 + n * m) * d)`` (tiled brute force); for ``d <= 6``, ``m >= 2560`` and
    ``n >= 2560`` the ``p``-to-``q`` part only looks at the candidates in a window around every
    query tile along one coordinate (module docstring; exact; 1.2x faster at n = m = 3000,
    d = 4).

    Threads: run it with one torch thread (``torch.set_num_threads(1)``, as the tests do). It
    issues many cache-sized ops; with more intra-op threads on a busy machine every op waits
    for a descheduled thread (measured 4-50x slower with 2 threads on the shared 2-core box).

    Args:
        p: samples of the first distribution, ``[..., n, d]`` (e.g. demonstration states).
        q: samples of the second distribution, ``[..., m, d]`` (e.g. policy states). The
            leading dims of ``p`` and ``q`` must broadcast; a ``p`` that is ``expand``-ed over
            a batch dim is processed once.
        k: which neighbour (the reference uses 3). Needs ``n > k`` and ``m >= k``.
        metric: ``"chebyshev"`` (L∞, the reference's) or ``"euclidean"`` (L2).

    Keyword Args:
        chunk_size: query points (over the whole batch) whose block minima are held at once;
            default: as many as fit in 64 MiB. Smaller values bound memory more tightly and do
            not change the result. Below ``n`` the within-``p`` distances are computed in both
            directions (measured ~1.1x slower).
        jitter: if > 0, add ``jitter * U[0, 1)`` noise to ``p`` first (the reference used
            ``1e-10``); default 0 (no noise, deterministic).
        generator: random generator for the jitter.
        dtype: compute and output dtype, ``torch.float32`` or ``torch.float64``. Default:
            compute in float32 (fast; ~1e-7 from a float64 computation) and return the result
            in the inputs' dtype (float64 inputs give a float64 tensor).
        self_distances: ``rho`` computed beforehand, ``knn_self_distances(p, k, metric)``
            (shape ``p.shape[:-1]``), for a ``p`` scored against many ``q`` in turn; the
            within-``p`` search is then skipped and the estimate is bitwise the same (for the
            same ``k``, ``metric`` and ``dtype``; other values give other estimates, they are
            not checked). Not with ``jitter``.

    Returns:
        The estimates, shape ``[...]`` (the broadcast batch shape).

    Raises:
        ValueError: on tensors that are not ``[..., points, d]``, mismatched ``d``, batch dims
            that do not broadcast, NaN/inf values, ``n <= k`` or ``m < k``, an unknown
            ``metric``, a bad ``k``/``chunk_size``/``jitter``/``dtype``, or ``self_distances``
            that are not a float tensor of shape ``p.shape[:-1]`` with finite values ``>= 0``
            (or come with ``jitter > 0``).

    Examples:
        >>> import torch
        >>> from torchrl_flair.divergence import knn_kl_divergence
        >>> g = torch.Generator().manual_seed(0)
        >>> p = torch.randn(2000, 2, generator=g)
        >>> q = torch.randn(2000, 2, generator=g) + torch.tensor([1.0, 0.0])  # true KL 0.5
        >>> round(float(knn_kl_divergence(p, q)), 1)
        0.5
        >>> candidates = torch.randn(8, 1500, 2, generator=g)  # one demo vs 8 rollout sets
        >>> knn_kl_divergence(p, candidates).shape
        torch.Size([8])
    """
    fn = "knn_kl_divergence"
    k, chunk_size = _check_knn_args(fn, k, metric, chunk_size)
    if isinstance(jitter, bool) or not isinstance(jitter, int | float):
        raise ValueError(f"{fn}: jitter must be a float >= 0, got {jitter!r}")
    if not (math.isfinite(jitter) and jitter >= 0):
        raise ValueError(f"{fn}: jitter must be a finite float >= 0, got {jitter!r}")
    if generator is not None and not isinstance(generator, torch.Generator):
        raise ValueError(f"{fn}: generator must be a torch.Generator, got {type(generator)}")
    given = p
    p, q, batch, out_dtype = _check_samples(p, q, dtype, fn)
    if self_distances is not None:
        _check_self_distances(fn, self_distances, given)
        if jitter > 0:
            raise ValueError(
                f"{fn}: self_distances cannot be combined with jitter > 0 (the jittered p has "
                "other within-sample distances)"
            )
        self_distances = self_distances[_unexpand_index(given)]
    dtype = p.dtype
    n, d, m = p.shape[-2], p.shape[-1], q.shape[-2]
    if n <= k:
        raise ValueError(f"{fn}: p needs more than k={k} points, got n={n}")
    if m < k:
        raise ValueError(f"{fn}: q needs at least k={k} points, got m={m}")
    if jitter > 0:
        noise = torch.rand(p.shape, generator=generator, dtype=dtype, device=p.device)
        p = p + jitter * noise
    device = p.device
    p_of, pair_p, pair_q, inverse = _pairs(p, q, batch)
    pf = p.reshape(-1, n, d).cpu()
    scale = _pow2_scale(pf)  # per sample of p; each (p, q) pair uses its p's scale
    pf = (pf * scale[:, None, None]).contiguous()
    qf = (q.reshape(-1, m, d).cpu()[pair_q] * scale[pair_p, None, None]).contiguous()
    rows = _chunk_rows(chunk_size, m, k, d)
    if self_distances is None:
        rho = _self_sq_dists(pf, k, metric, _chunk_rows(chunk_size, n, k, d)).sqrt_()
    else:  # the caller's rho, in p's scaled units (exact: the scales are powers of two)
        rho = self_distances.reshape(-1, n).cpu().to(dtype) * scale[:, None]
    if d <= _WINDOW_MAX_D and m >= _WINDOW_MIN_M and n >= _WINDOW_MIN_N:
        nu2 = _kth_sq_dists_windowed(pf, qf, pair_p, k, metric=metric, chunk_rows=rows)
    else:
        pairs = torch.arange(len(pair_p))
        nu2 = _kth_sq_dists(
            pf, qf, pair_p, pairs, k, self_pairs=False, metric=metric, chunk_rows=rows
        )
    # both distances of a pair are in its p's units, so the scale cancels in the difference
    clip = (_CLIP * scale)[:, None]
    # logs and means in float64: cheap, and keeps float32 rounding out of the n-term sums
    log_rho = rho.clamp_min_(clip).double().log_().mean(-1)
    log_nu = nu2.sqrt_().clamp_min_(clip[pair_p]).double().log_().mean(-1)
    kl = math.log(m) - math.log(n - 1) + d * (log_nu[inverse] - log_rho[p_of])
    return kl.view(batch).to(device=device, dtype=out_dtype)


def _kde_factor(fn: str, bandwidth: object, size: int, d: int) -> float:
    if isinstance(bandwidth, str):
        if bandwidth == "scott":
            return size ** (-1.0 / (d + 4))
        if bandwidth == "silverman":
            return (size * (d + 2) / 4.0) ** (-1.0 / (d + 4))
        raise ValueError(
            f"{fn}: bandwidth must be 'scott', 'silverman' or a positive float, got {bandwidth!r}"
        )
    if isinstance(bandwidth, bool) or not isinstance(bandwidth, int | float):
        raise ValueError(
            f"{fn}: bandwidth must be 'scott', 'silverman' or a positive float, got {bandwidth!r}"
        )
    if not (math.isfinite(bandwidth) and bandwidth > 0):
        raise ValueError(f"{fn}: a float bandwidth must be finite and > 0, got {bandwidth!r}")
    return float(bandwidth)


def _whitener(fn: str, name: str, z: Tensor, factor: float) -> tuple[Tensor, Tensor]:
    """Cholesky factor of the kernel covariance ``factor^2 * cov(z)`` per batch element and the
    Gaussian log-normaliser ``-0.5 * log det(2 pi H)``."""
    centred = z - z.mean(-2, keepdim=True)
    cov = centred.transpose(-1, -2) @ centred / (z.shape[-2] - 1)
    chol, info = torch.linalg.cholesky_ex(cov * factor**2)
    if bool((info != 0).any()):
        raise ValueError(
            f"{fn}: the sample covariance of {name} is singular (a constant or linearly dependent "
            "coordinate, or fewer than d + 1 distinct points); a Gaussian KDE needs full rank"
        )
    d = z.shape[-1]
    log_norm = -0.5 * d * math.log(2 * math.pi) - chol.diagonal(dim1=-2, dim2=-1).log().sum(-1)
    return chol, log_norm


def _kde_log_density(
    x: Tensor,
    centres: Tensor,
    chol: Tensor,
    log_norm: Tensor,
    leave_one_out: bool,
    rows: int | None,
) -> Tensor:
    """``log (1/N) sum_j N(x_i; centres_j, H)`` for ``x: [B, n, d]``, ``centres: [B, N, d]``
    (leave-one-out: ``x is centres`` and j = i is skipped), ``rows`` query points per batch
    element at a time (default: ``B * rows * N`` about ``_KDE_FLOATS``)."""
    if rows is None:
        rows = max(1, _KDE_FLOATS // (x.shape[0] * centres.shape[-2]))
    zx = torch.linalg.solve_triangular(chol, x.transpose(-1, -2), upper=False).transpose(-1, -2)
    zc = (
        zx
        if leave_one_out
        else torch.linalg.solve_triangular(chol, centres.transpose(-1, -2), upper=False)
        .transpose(-1, -2)
        .contiguous()
    )
    sq_c = zc.square().sum(-1)  # [B, N]
    count = centres.shape[-2] - (1 if leave_one_out else 0)
    out = torch.empty(x.shape[:-1], dtype=x.dtype)
    for r0 in range(0, x.shape[-2], rows):
        r1 = min(r0 + rows, x.shape[-2])
        za = zx[:, r0:r1]
        # -0.5 * |za - zc|^2 = za.zc - 0.5 |za|^2 - 0.5 |zc|^2 ; clamp: never above 0
        e = torch.baddbmm(sq_c[:, None, :], za, zc.transpose(-1, -2), beta=-0.5)
        e -= 0.5 * za.square().sum(-1, keepdim=True)
        e.clamp_(max=0.0)
        if leave_one_out:
            e[:, torch.arange(r1 - r0), torch.arange(r0, r1)] = -math.inf
        out[:, r0:r1] = torch.logsumexp(e, -1)
    return out + (log_norm[:, None] - math.log(count))


@torch.no_grad()
def kde_kl_divergence(
    p: Tensor,
    q: Tensor,
    bandwidth: Literal["scott", "silverman"] | float = "scott",
    *,
    chunk_size: int | None = None,
    dtype: torch.dtype | None = None,
) -> Tensor:
    r"""Gaussian-KDE plug-in estimate of KL(p‖q) from samples.

    .. math::

        \widehat{KL}(p\|q) = \frac{1}{n}\sum_{i=1}^{n}
            \left(\log \hat p_{-i}(x_i) - \log \hat q(x_i)\right)

    with :math:`\hat p_{-i}` the leave-one-out Gaussian KDE of ``p`` (the point itself left out)
    and :math:`\hat q` the Gaussian KDE of ``q``. Each KDE uses the kernel covariance
    ``factor**2 * cov(sample)`` (its own sample's covariance), as ``scipy.stats.gaussian_kde``
    does: ``"scott"`` is ``N**(-1/(d+4))``, ``"silverman"`` is ``(N*(d+2)/4)**(-1/(d+4))``
    (``N`` the sample size), a float is the factor itself. Sums of kernels are done with
    ``logsumexp``, so far-away points do not underflow to ``log 0``.

    Plug-in KDE estimates are biased (the kernel smooths both densities) and degrade quickly
    with the dimension; the reference does not use one (its k-NN estimator is
    :func:`knn_kl_divergence`). Cost is ``O(B * (n^2 + n * m) * d)``; memory
    ``B * chunk_size * max(n, m)`` kernel values at once.

    Args:
        p: samples of the first distribution, ``[..., n, d]`` with ``n >= 2``.
        q: samples of the second distribution, ``[..., m, d]`` with ``m >= 2``. Leading dims
            broadcast as in :func:`knn_kl_divergence`.
        bandwidth: ``"scott"``, ``"silverman"`` or a positive float factor.

    Keyword Args:
        chunk_size: query points of ``p`` evaluated at once per batch element (default: as
            many as keep ~16 MiB of kernel values over the whole batch). Does not change the
            result.
        dtype: compute and output dtype, ``torch.float32`` or ``torch.float64``. Default:
            compute in float32 and return in the inputs' dtype.

    Returns:
        The estimates, shape ``[...]``.

    Raises:
        ValueError: on bad shapes, mismatched ``d``, non-broadcasting batch dims, NaN/inf
            values, ``n < 2`` or ``m < 2``, an unknown or non-positive ``bandwidth``, or a
            singular sample covariance.

    Examples:
        >>> import torch
        >>> from torchrl_flair.divergence import kde_kl_divergence
        >>> g = torch.Generator().manual_seed(0)
        >>> p = torch.randn(2000, 2, generator=g)
        >>> q = torch.randn(2000, 2, generator=g) + torch.tensor([1.0, 0.0])  # true KL 0.5
        >>> round(float(kde_kl_divergence(p, q)), 1)
        0.5
    """
    fn = "kde_kl_divergence"
    if chunk_size is not None:
        chunk_size = _check_count(fn, "chunk_size", chunk_size, 1)
    p, q, batch, out_dtype = _check_samples(p, q, dtype, fn)
    n, d, m = p.shape[-2], p.shape[-1], q.shape[-2]
    if n < 2:
        raise ValueError(f"{fn}: p needs at least 2 points, got n={n}")
    if m < 2:
        raise ValueError(f"{fn}: q needs at least 2 points, got m={m}")
    fp, fq = _kde_factor(fn, bandwidth, n, d), _kde_factor(fn, bandwidth, m, d)
    device = p.device
    p_of, pair_p, pair_q, inverse = _pairs(p, q, batch)
    pf = p.reshape(-1, n, d).cpu()
    pf = pf - pf.mean(-2, keepdim=True)  # KDE values do not change under a common shift
    chol_p, norm_p = _whitener(fn, "p", pf, fp)
    log_p = _kde_log_density(pf, pf, chol_p, norm_p, True, chunk_size).mean(-1)
    xs = pf[pair_p]
    qs = q.reshape(-1, m, d).cpu()[pair_q]
    qs = qs - (p.reshape(-1, n, d).cpu()[pair_p].mean(-2, keepdim=True))  # same shift as xs
    chol_q, norm_q = _whitener(fn, "q", qs, fq)
    log_q = _kde_log_density(xs, qs, chol_q, norm_q, False, chunk_size).mean(-1)
    kl = log_p[p_of] - log_q[inverse]
    return kl.view(batch).to(device=device, dtype=out_dtype)
