"""Evaluation metrics on the evaluation region M_eval = U & V (SPEC §5).

Floor is the positive class and every count (TP, FP, FN, TN) is taken on M_eval only.
Maps are binary: bool arrays, or numeric arrays read as floor where the value is >= 0.5
(0/1 or 0/255 maps, float probabilities). NumPy arrays and torch tensors are both accepted;
results are NumPy (float64 for scores, int64 for counts and indices).

Shapes: one observation's maps are ``(H, W)``; a batch of deterministic predictions is
``(N, H, W)``; K samples per observation are ``(N, K, H, W)`` scored against ground truth
F* and an evaluation mask of shape ``(N, H, W)``.

How the batch is vectorised: the maps are bit-packed along the cells (64 cells per
uint64 word), and every set size and intersection |A & B & M_eval| is a popcount of a
bitwise AND of packed words, broadcast over the batch (and over samples). The K x K
sample-pair intersections restricted to M_eval (the samples' Gram matrix) give the
pairwise Jaccard distances, MES and the per-cell variance (see :func:`stochastic`) in
exact integer arithmetic. The square erosions and dilations of the boundary study are
separable AND / OR window reductions over the whole batch, built by doubling.

Conventions:
    - Empty sets: when A and B both have no floor on M_eval, IoU(A, B) = F1 = 1 and the
      Jaccard distance d(A, B) = 1 - IoU = |A ^ B| / |A | B| is 0, so d(A, A) = 0 always.
    - Erosions count cells outside the canvas as floor (the canvas edge is not a floor /
      non-floor transition); dilations count them as empty.
    - A ratio over an empty M_eval (UMR, Var) is NaN; the SPEC §2 invariants forbid an
      empty M_eval in the data.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    import torch

    MapArray = np.ndarray | torch.Tensor
else:
    MapArray = Any

BOUNDARY_RADIUS: int = 7
"""Radius r (cells) of the boundary study (SPEC §5): ``(2r+1) x (2r+1)`` squares."""

COVERAGE_THRESHOLD: float = 0.1
"""A ground-truth solution is covered when some sample lies within Jaccard distance < 0.1."""

_POPCOUNT8 = np.array([bin(value).count("1") for value in range(256)], dtype=np.uint8)


# --------------------------------------------------------------------------- input handling


def _to_numpy(values: MapArray) -> np.ndarray:
    """A NumPy view of an array or a torch tensor (detached and moved to the CPU)."""
    if hasattr(values, "detach") and hasattr(values, "cpu"):
        values = values.detach().cpu().numpy()
    return np.asarray(values)


def as_binary(maps: MapArray) -> np.ndarray:
    """Read maps as bool: bool stays as is, numbers are floor where >= 0.5.

    Args:
        maps: NumPy array or torch tensor of any shape, bool or numeric.

    Returns:
        bool array of the same shape.
    """
    maps = _to_numpy(maps)
    return maps if maps.dtype == np.bool_ else maps >= 0.5


def _check_maps(name: str, maps: np.ndarray, ndim: int) -> None:
    if maps.ndim != ndim:
        raise ValueError(f"{name} must have {ndim} dimensions, got shape {maps.shape}")


def _check_same(name: str, maps: np.ndarray, expected: tuple[int, ...], what: str) -> None:
    if maps.shape != expected:
        raise ValueError(f"{name} has shape {maps.shape}, expected {expected} ({what})")


# --------------------------------------------------------------------------- packed counting


def _pack(maps: np.ndarray) -> np.ndarray:
    """Bit-pack bool maps ``(..., H, W)`` into uint64 words ``(..., ceil(H W / 64))``.

    Padding bits are zero, so they never count in an intersection.
    """
    flat = maps.reshape(*maps.shape[:-2], -1)
    packed = np.packbits(flat, axis=-1)
    pad = -packed.shape[-1] % 8
    if pad:
        packed = np.concatenate(
            [packed, np.zeros((*packed.shape[:-1], pad), dtype=np.uint8)], axis=-1
        )
    return np.ascontiguousarray(packed).view(np.uint64)


def _popcount(words: np.ndarray) -> np.ndarray:
    """Number of set bits over the last axis of uint64 ``(..., W)``, int64 ``(...)``."""
    if hasattr(np, "bitwise_count"):
        return np.bitwise_count(words).sum(axis=-1, dtype=np.int64)
    # NumPy < 2.0 has no bitwise_count: count the bytes with a lookup table.
    as_bytes = words.view(np.uint8)
    return _POPCOUNT8[as_bytes].sum(axis=-1, dtype=np.int64)


def _cross_counts(first: np.ndarray, second: np.ndarray) -> np.ndarray:
    """All intersection sizes between two packed stacks.

    Args:
        first: uint64 ``(..., K, W)``; second: uint64 ``(..., J, W)`` with broadcastable
            leading dims.

    Returns:
        int64 ``(..., K, J)`` with entry ``[k, j] = |first_k & second_j|``. The loop runs
        over K (small) only; each step is vectorised over the batch and over J.
    """
    columns = [_popcount(first[..., k, None, :] & second) for k in range(first.shape[-2])]
    return np.stack(columns, axis=-2)


def _distance_from_counts(intersection: np.ndarray, size_a: np.ndarray,
                          size_b: np.ndarray) -> np.ndarray:
    """Jaccard distance |A ^ B| / |A | B| from int counts; 0 where the union is empty.

    Dividing the symmetric difference (rather than taking 1 - IoU) rounds once, so a
    distance of exactly 1/10 compares equal to 0.1 against the coverage threshold.
    """
    union = size_a + size_b - intersection
    distance = np.zeros(np.broadcast(intersection, union).shape, dtype=np.float64)
    np.divide(union - intersection, union, out=distance, where=union > 0)
    return distance


def _safe_ratio(numerator: np.ndarray, denominator: np.ndarray) -> np.ndarray:
    """numerator / denominator as float64; NaN where the denominator is 0."""
    ratio = np.full(np.broadcast(numerator, denominator).shape, np.nan, dtype=np.float64)
    np.divide(numerator, denominator, out=ratio, where=denominator > 0)
    return ratio


def _stack_against(samples: np.ndarray, reference: np.ndarray, eval_mask: np.ndarray,
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pack K samples and one reference map per observation, both restricted to M_eval.

    Returns:
        (sample words ``(N, K, W)``, reference words ``(N, 1, W)``, |M_eval| int64 ``(N,)``).
    """
    mask_words = _pack(eval_mask)
    sample_words = _pack(samples) & mask_words[:, None]
    reference_words = (_pack(reference) & mask_words)[:, None]
    return sample_words, reference_words, _popcount(mask_words)


def _sample_variance(gram: np.ndarray, region_size: np.ndarray) -> np.ndarray:
    """Mean over a region of the per-cell variance p(1 - p) of K binary samples.

    With c the number of samples that say floor on a cell, p(1 - p) = c (K - c) / K^2, and
    over the region sum c = sum_k |Y_k| and sum c^2 = sum_{k, l} |Y_k & Y_l| (the Gram
    matrix of the samples restricted to the region), so the mean is exact from counts.

    Args:
        gram: int64 ``(N, K, K)`` intersections restricted to the region.
        region_size: int64 ``(N,)`` cells in the region.

    Returns:
        float64 ``(N,)``; NaN where the region is empty.
    """
    k = gram.shape[-1]
    sizes = np.diagonal(gram, axis1=-2, axis2=-1).sum(axis=-1)
    spread = k * sizes - gram.sum(axis=(-2, -1))
    return _safe_ratio(spread, region_size * (k * k))


# --------------------------------------------------------------------------- fidelity


def confusion_counts(pred: MapArray, gt: MapArray, eval_mask: MapArray) -> dict[str, np.ndarray]:
    """TP, FP, FN, TN of floor predictions, counted on M_eval only.

    Args:
        pred: binary maps ``(..., H, W)``, e.g. ``(N, H, W)`` or ``(N, K, H, W)``.
        gt: F*, binary; same shape as ``pred``, or with one dimension fewer (``(N, H, W)``
            for ``(N, K, H, W)`` predictions: broadcast over K), or NumPy-broadcastable.
        eval_mask: M_eval, binary, shaped like ``gt``.

    Returns:
        dict of int64 arrays ``tp, fp, fn, tn`` with the broadcast leading shape ``(...)``.
    """
    pred, gt, eval_mask = as_binary(pred), as_binary(gt), as_binary(eval_mask)
    if pred.ndim < 2:
        raise ValueError(f"pred must be maps (..., H, W), got shape {pred.shape}")
    if gt.ndim == pred.ndim - 1:
        gt = gt[..., None, :, :]
    if eval_mask.ndim == pred.ndim - 1:
        eval_mask = eval_mask[..., None, :, :]
    if not (pred.shape[-2:] == gt.shape[-2:] == eval_mask.shape[-2:]):
        raise ValueError(
            f"map sizes differ: pred {pred.shape}, gt {gt.shape}, eval_mask {eval_mask.shape}"
        )
    mask_words = _pack(eval_mask)
    pred_words = _pack(pred) & mask_words
    gt_words = _pack(gt) & mask_words
    tp = _popcount(pred_words & gt_words)
    predicted, actual, region = _popcount(pred_words), _popcount(gt_words), _popcount(mask_words)
    shape = np.broadcast_shapes(tp.shape, predicted.shape, actual.shape, region.shape)
    tp = np.broadcast_to(tp, shape)
    fp = predicted - tp
    fn = actual - tp
    tn = region - tp - fp - fn
    return {"tp": tp.copy(), "fp": np.broadcast_to(fp, shape).copy(),
            "fn": np.broadcast_to(fn, shape).copy(), "tn": np.broadcast_to(tn, shape).copy()}


def fidelity_from_counts(counts: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """UMR, IoU and F1 from confusion counts (any shape).

    UMR = (FP + FN) / |M_eval| (NaN for an empty M_eval); IoU = TP / (TP + FP + FN) and
    F1 = 2 TP / (2 TP + FP + FN), both 1 when TP + FP + FN = 0 (no floor in either map).

    Returns:
        dict of float64 arrays ``umr, iou, f1`` with the shape of the counts.
    """
    tp, fp, fn, tn = (np.asarray(counts[key], dtype=np.int64) for key in ("tp", "fp", "fn", "tn"))
    errors = fp + fn
    region = tp + errors + tn
    iou = np.ones(tp.shape, dtype=np.float64)
    np.divide(tp, tp + errors, out=iou, where=tp + errors > 0)
    f1 = np.ones(tp.shape, dtype=np.float64)
    np.divide(2 * tp, 2 * tp + errors, out=f1, where=tp + errors > 0)
    return {"umr": _safe_ratio(errors, region), "iou": iou, "f1": f1}


def fidelity(pred: MapArray, gt: MapArray, eval_mask: MapArray) -> dict[str, np.ndarray]:
    """Per-observation fidelity of deterministic predictions on M_eval.

    Args:
        pred: binary ``(N, H, W)`` (clamped completions).
        gt: F*, binary ``(N, H, W)``.
        eval_mask: M_eval, binary ``(N, H, W)``.

    Returns:
        dict of float64 ``(N,)`` arrays ``umr`` (lower is better), ``iou``, ``f1``.
    """
    pred, gt, eval_mask = as_binary(pred), as_binary(gt), as_binary(eval_mask)
    _check_maps("pred", pred, 3)
    _check_same("gt", gt, pred.shape, "pred's shape")
    _check_same("eval_mask", eval_mask, pred.shape, "pred's shape")
    return fidelity_from_counts(confusion_counts(pred, gt, eval_mask))


def per_sample_fidelity(samples: MapArray, gt: MapArray,
                        eval_mask: MapArray) -> dict[str, np.ndarray]:
    """Fidelity of each of K samples per observation.

    Args:
        samples: binary ``(N, K, H, W)``.
        gt: F*, binary ``(N, H, W)``.
        eval_mask: M_eval, binary ``(N, H, W)``.

    Returns:
        dict of float64 ``(N, K)`` arrays ``umr, iou, f1``.
    """
    samples, gt, eval_mask = _check_sample_inputs(samples, gt, eval_mask)
    return fidelity_from_counts(confusion_counts(samples, gt, eval_mask))


def micro_iou(pred: MapArray, gt: MapArray, eval_mask: MapArray) -> float:
    """Micro-averaged IoU: TP, FP, FN summed over the whole batch, then one ratio.

    Used for validation model selection (SPEC §5).

    Args:
        pred, gt, eval_mask: binary maps as for :func:`confusion_counts`.

    Returns:
        sum TP / sum (TP + FP + FN); 1.0 when that denominator is 0.
    """
    counts = confusion_counts(pred, gt, eval_mask)
    tp = int(counts["tp"].sum())
    union = tp + int(counts["fp"].sum()) + int(counts["fn"].sum())
    return tp / union if union > 0 else 1.0


# --------------------------------------------------------------------------- Jaccard distances


def jaccard_distance(a: MapArray, b: MapArray, eval_mask: MapArray) -> np.ndarray:
    """Masked Jaccard distance d(A, B) = 1 - IoU(A & M_eval, B & M_eval).

    Args:
        a, b: binary maps ``(..., H, W)``; eval_mask: binary ``(..., H, W)``; all
            NumPy-broadcastable.

    Returns:
        float64 array of the broadcast leading shape (0-d for single maps); 0 when neither
        map has floor on M_eval, so d(A, A) = 0.
    """
    a, b, eval_mask = as_binary(a), as_binary(b), as_binary(eval_mask)
    mask_words = _pack(eval_mask)
    a_words, b_words = _pack(a) & mask_words, _pack(b) & mask_words
    return _distance_from_counts(_popcount(a_words & b_words), _popcount(a_words),
                                 _popcount(b_words))


def cross_jaccard_distances(first: MapArray, second: MapArray,
                            eval_mask: MapArray) -> np.ndarray:
    """Masked Jaccard distances between every map of one stack and every map of another.

    Args:
        first: binary ``(..., K, H, W)``; second: binary ``(..., J, H, W)``.
        eval_mask: M_eval, binary ``(..., H, W)`` (one mask per leading index).

    Returns:
        float64 ``(..., K, J)`` with entry ``[k, j] = d(first_k, second_j)``.
    """
    first, second, eval_mask = as_binary(first), as_binary(second), as_binary(eval_mask)
    if first.ndim < 3 or second.ndim < 3 or eval_mask.ndim < 2:
        raise ValueError(
            f"expected stacks (..., K, H, W), (..., J, H, W) and a mask (..., H, W); got "
            f"{first.shape}, {second.shape}, {eval_mask.shape}"
        )
    mask_words = _pack(eval_mask)[..., None, :]
    first_words = _pack(first) & mask_words
    second_words = _pack(second) & mask_words
    intersections = _cross_counts(first_words, second_words)
    return _distance_from_counts(intersections, _popcount(first_words)[..., :, None],
                                 _popcount(second_words)[..., None, :])


def pairwise_jaccard_distances(samples: MapArray, eval_mask: MapArray) -> np.ndarray:
    """Masked Jaccard distances between the K samples of each observation.

    Args:
        samples: binary ``(N, K, H, W)``; eval_mask: M_eval, binary ``(N, H, W)``.

    Returns:
        float64 ``(N, K, K)``, symmetric with a zero diagonal.
    """
    samples, eval_mask = as_binary(samples), as_binary(eval_mask)
    _check_maps("samples", samples, 4)
    _check_same("eval_mask", eval_mask, samples.shape[:1] + samples.shape[2:], "(N, H, W)")
    mask_words = _pack(eval_mask)[:, None]
    words = _pack(samples) & mask_words
    gram = _cross_counts(words, words)
    sizes = np.diagonal(gram, axis1=-2, axis2=-1)
    return _distance_from_counts(gram, sizes[..., :, None], sizes[..., None, :])


# --------------------------------------------------------------------------- stochastic


def _check_sample_inputs(samples: MapArray, gt: MapArray, eval_mask: MapArray,
                         mask_name: str = "eval_mask",
                         ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    samples, gt, eval_mask = as_binary(samples), as_binary(gt), as_binary(eval_mask)
    _check_maps("samples", samples, 4)
    if samples.shape[1] < 1:
        raise ValueError("samples must hold at least one sample per observation (K >= 1)")
    expected = samples.shape[:1] + samples.shape[2:]
    _check_same("gt", gt, expected, "(N, H, W) of the samples")
    _check_same(mask_name, eval_mask, expected, "(N, H, W) of the samples")
    return samples, gt, eval_mask


def stochastic(samples: MapArray, gt: MapArray, eval_mask: MapArray) -> dict[str, np.ndarray]:
    """Sample-based metrics of K completions per observation (SPEC §5).

    - ``mes``: masked energy score (lower is better),
      MES = (1/K) sum_k d(Y_k, F*) - 1/(2K(K-1)) sum_{k != l} d(Y_k, Y_l), with d the masked
      Jaccard distance; for K = 1 only the first term remains (MES = 1 - IoU).
    - ``iou_mean``: mean_k IoU(Y_k, F*); ``iou_best``: max_k IoU(Y_k, F*) (oracle best-of-K).
    - ``var``: mean over M_eval of the per-cell population variance p(1 - p), p the fraction
      of the K samples that say floor (NaN for an empty M_eval).
    - ``best_index``: int64 index of the best-IoU sample (the first one on ties);
      ``umr_best``, ``f1_best``: UMR and F1 of that sample (the best-of-K fidelity table).

    Args:
        samples: binary ``(N, K, H, W)``, already clamped.
        gt: F*, binary ``(N, H, W)``.
        eval_mask: M_eval, binary ``(N, H, W)``.

    Returns:
        dict of ``(N,)`` arrays (float64, except ``best_index``).
    """
    samples, gt, eval_mask = _check_sample_inputs(samples, gt, eval_mask)
    k = samples.shape[1]
    sample_words, gt_words, region = _stack_against(samples, gt, eval_mask)
    gram = _cross_counts(sample_words, sample_words)
    sizes = np.diagonal(gram, axis1=-2, axis2=-1)
    gt_size = _popcount(gt_words)
    tp = _popcount(sample_words & gt_words)
    fp, fn = sizes - tp, gt_size - tp
    scores = fidelity_from_counts({"tp": tp, "fp": fp, "fn": fn,
                                   "tn": region[:, None] - tp - fp - fn})
    iou = scores["iou"]
    to_truth = _distance_from_counts(tp, sizes, gt_size).mean(axis=1)
    if k > 1:
        between = _distance_from_counts(gram, sizes[..., :, None], sizes[..., None, :])
        mes = to_truth - between.sum(axis=(1, 2)) / (2 * k * (k - 1))
    else:
        mes = to_truth
    best = np.argmax(iou, axis=1)
    rows = np.arange(iou.shape[0])
    return {
        "mes": mes,
        "iou_mean": iou.mean(axis=1),
        "iou_best": iou[rows, best],
        "var": _sample_variance(gram, region),
        "best_index": best.astype(np.int64),
        "umr_best": scores["umr"][rows, best],
        "f1_best": scores["f1"][rows, best],
    }


def best_of_k_curve(samples: MapArray, gt: MapArray, eval_mask: MapArray) -> np.ndarray:
    """Best-of-k IoU for k = 1..K over the first k samples (K-sensitivity table).

    Args:
        samples: binary ``(N, K, H, W)``; gt: F* ``(N, H, W)``; eval_mask: M_eval ``(N, H, W)``.

    Returns:
        float64 ``(N, K)``; column ``k - 1`` is max IoU of samples ``0..k-1`` (non-decreasing
        along K; the last column is ``iou_best`` of :func:`stochastic`).
    """
    iou = per_sample_fidelity(samples, gt, eval_mask)["iou"]
    return np.maximum.accumulate(iou, axis=1)


# --------------------------------------------------------------------------- boundary study


def _take(maps: np.ndarray, axis: int, start: int, length: int) -> np.ndarray:
    index = [slice(None)] * maps.ndim
    index[axis] = slice(start, start + length)
    return maps[tuple(index)]


def _window_reduce(maps: np.ndarray, width: int, axis: int, reduce: np.ufunc,
                   outside: bool) -> np.ndarray:
    """AND / OR of every centred window of ``width`` cells along one axis.

    The map is padded with ``outside`` and windows are built by doubling: after step s each
    cell holds the reduction of the 2^s cells from it onwards, and two overlapping spans give
    any width. That is O(log width) whole-batch boolean operations per axis.
    """
    half = width // 2
    padding = [(0, 0)] * maps.ndim
    padding[axis] = (half, width - 1 - half)
    acc, span = np.pad(maps, padding, constant_values=outside), 1
    while 2 * span <= width:
        length = acc.shape[axis] - span
        acc = reduce(_take(acc, axis, 0, length), _take(acc, axis, span, length))
        span *= 2
    size = maps.shape[axis]
    return reduce(_take(acc, axis, 0, size), _take(acc, axis, width - span, size))


def _square_filter(maps: MapArray, width: int, reduce: np.ufunc, outside: bool) -> np.ndarray:
    if int(width) != width or width < 1 or width % 2 == 0:
        raise ValueError(f"square width must be an odd positive integer, got {width}")
    maps = as_binary(maps)
    if maps.ndim < 2:
        raise ValueError(f"expected maps (..., H, W), got shape {maps.shape}")
    # A square is separable: reduce the rows' windows, then the columns'.
    rows = _window_reduce(maps, int(width), -1, reduce, outside)
    return _window_reduce(rows, int(width), -2, reduce, outside)


def erode_square(maps: MapArray, width: int) -> np.ndarray:
    """Binary erosion by a ``width x width`` square, outside the canvas counted as floor.

    Counting outside as floor (border value 1) means the canvas edge is not a floor /
    non-floor transition: floor touching the edge of the map is not eroded from there.
    Equal to ``scipy.ndimage.binary_erosion(..., border_value=1)`` per map.

    Args:
        maps: binary ``(..., H, W)``; each map is eroded on its own. width: odd, >= 1.

    Returns:
        bool ``(..., H, W)``.
    """
    return _square_filter(maps, width, np.logical_and, True)


def dilate_square(maps: MapArray, width: int) -> np.ndarray:
    """Binary dilation by a ``width x width`` square (outside the canvas is empty).

    Args:
        maps: binary ``(..., H, W)``; each map is dilated on its own. width: odd, >= 1.

    Returns:
        bool ``(..., H, W)``.
    """
    return _square_filter(maps, width, np.logical_or, False)


def floor_edge(floor: MapArray) -> np.ndarray:
    """The 1-cell floor edge: F* minus its 3 x 3 erosion (border counted as floor).

    Args:
        floor: F*, binary ``(..., H, W)``.

    Returns:
        bool ``(..., H, W)``: floor cells with a non-floor cell among their 8 neighbours.
    """
    floor = as_binary(floor)
    return floor & ~erode_square(floor, 3)


def boundary_sets(floor: MapArray, unobserved: MapArray,
                  radius: int = BOUNDARY_RADIUS) -> tuple[np.ndarray, np.ndarray]:
    """Interior and boundary cell sets of the boundary-variance study (SPEC §5).

    interior = erode(F*, (2r+1) square) & U; boundary = dilate(edge, (2r+1) square) & F* & U
    with edge = :func:`floor_edge`. Erosions count outside the canvas as floor. The two sets
    may share a one-cell band (cells exactly r + 1 from non-floor).

    Args:
        floor: F*, binary ``(..., H, W)``; unobserved: U, binary ``(..., H, W)``.
        radius: r in cells, >= 0.

    Returns:
        (interior, boundary), bool ``(..., H, W)`` each.
    """
    if int(radius) != radius or radius < 0:
        raise ValueError(f"radius must be a non-negative integer, got {radius}")
    floor, unobserved = as_binary(floor), as_binary(unobserved)
    if floor.shape != unobserved.shape or floor.ndim < 2:
        raise ValueError(f"floor {floor.shape} and unobserved {unobserved.shape} must be "
                         "maps (..., H, W) of one shape")
    width = 2 * int(radius) + 1
    interior = erode_square(floor, width) & unobserved
    boundary = dilate_square(floor_edge(floor), width) & floor & unobserved
    return interior, boundary


def boundary_variance(samples: MapArray, gt: MapArray, unobserved: MapArray,
                      radius: int = BOUNDARY_RADIUS) -> dict[str, np.ndarray]:
    """Mean per-cell sample variance p(1 - p) on the interior and boundary sets.

    Args:
        samples: binary ``(N, K, H, W)``.
        gt: F*, binary ``(N, H, W)``.
        unobserved: U, binary ``(N, H, W)``.
        radius: boundary radius r in cells (default 7, SPEC §5).

    Returns:
        dict with float64 ``(N,)`` ``var_interior``, ``var_boundary`` (NaN where the set is
        empty) and int64 ``(N,)`` set sizes ``n_interior``, ``n_boundary``.
    """
    samples, gt, unobserved = _check_sample_inputs(samples, gt, unobserved, "unobserved")
    interior, boundary = boundary_sets(gt, unobserved, radius)
    sample_words = _pack(samples)
    result: dict[str, np.ndarray] = {}
    for name, region in (("interior", interior), ("boundary", boundary)):
        region_words = _pack(region)
        words = sample_words & region_words[:, None]
        size = _popcount(region_words)
        result[f"var_{name}"] = _sample_variance(_cross_counts(words, words), size)
        result[f"n_{name}"] = size
    return result


# --------------------------------------------------------------------------- multi-solution


def multi_solution(samples: MapArray, solutions: MapArray, eval_mask: MapArray,
                   threshold: float = COVERAGE_THRESHOLD) -> dict[str, float]:
    """Distributional metrics of K samples against J valid solutions of one conditioning.

    With D[k, j] = d(Y_k, G_j) the masked Jaccard distances:

    - ``d_pg``: mean_k min_j D (precision: each sample near some solution);
    - ``d_gp``: mean_j min_k D (recall: each solution near some sample);
    - ``d_sym``: (d_pg + d_gp) / 2, a symmetric Chamfer distance;
    - ``coverage``: fraction of solutions with min_k D < ``threshold``;
    - ``diversity``: mean of d(Y_k, Y_l) over ordered pairs k != l; 0.0 when K = 1 (a single
      sample has no spread).

    Args:
        samples: binary ``(K, H, W)``; solutions: binary ``(J, H, W)``;
        eval_mask: M_eval of the synthetic case, binary ``(H, W)``.
        threshold: coverage distance threshold (0.1 in the paper).

    Returns:
        dict of Python floats.
    """
    samples, solutions, eval_mask = (as_binary(samples), as_binary(solutions),
                                     as_binary(eval_mask))
    _check_maps("samples", samples, 3)
    _check_maps("solutions", solutions, 3)
    _check_same("eval_mask", eval_mask, samples.shape[1:], "(H, W) of the samples")
    _check_same("solutions", solutions, solutions.shape[:1] + samples.shape[1:],
                "(J, H, W) with the samples' H, W")
    if samples.shape[0] < 1 or solutions.shape[0] < 1:
        raise ValueError("need at least one sample and one solution")
    to_solutions = cross_jaccard_distances(samples, solutions, eval_mask)
    d_pg = float(to_solutions.min(axis=1).mean())
    nearest_sample = to_solutions.min(axis=0)
    d_gp = float(nearest_sample.mean())
    k = samples.shape[0]
    if k > 1:
        between = cross_jaccard_distances(samples, samples, eval_mask)
        diversity = float(between.sum() / (k * (k - 1)))
    else:
        diversity = 0.0
    return {
        "d_pg": d_pg,
        "d_gp": d_gp,
        "d_sym": 0.5 * (d_pg + d_gp),
        "coverage": float(np.mean(nearest_sample < threshold)),
        "diversity": diversity,
    }


# --------------------------------------------------------------------------- aggregation


def mean_std(values: MapArray) -> tuple[float, float]:
    """Mean and population standard deviation over observations, ignoring non-finite values.

    Args:
        values: per-observation scores, any shape (flattened).

    Returns:
        (mean, std) as Python floats; (NaN, NaN) when no value is finite.
    """
    values = _to_numpy(values).astype(np.float64).ravel()
    finite = values[np.isfinite(values)]
    if finite.size == 0:
        return float("nan"), float("nan")
    return float(finite.mean()), float(finite.std())
