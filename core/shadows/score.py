"""Scores of a shadow technique against a reference (normally the ray-traced shadows).

A pixel of light l is *shadowed* where its visibility S < 0.5 (so a PCF
fraction counts by majority).  Over the compared pixels and all lights:

- ``fraction_differ``: the fraction of (pixel, light) pairs whose
  shadowed/lit state differs;
- ``iou_shadowed``: |A and B| / |A or B| of the shadowed pairs A (tested)
  and B (reference); 1 when neither has any shadow.
"""

from __future__ import annotations

import numpy as np

THRESHOLD = 0.5


def _shadow_and_cover(x, field):
    """(L, H, W) visibility and (H, W) coverage of a Result or an array."""
    if hasattr(x, "shadow") and hasattr(x, "alpha"):
        return np.asarray(x.shadow), np.asarray(x.alpha) > 0
    arr = np.asarray(x)
    if arr.ndim == 2:
        arr = arr[None]
    if arr.ndim != 3 or arr.dtype.kind not in "biuf":
        raise ValueError(
            f"{field}: expected a core.Result or an (L, H, W) visibility array, got "
            f"{type(x).__name__} of shape {getattr(arr, 'shape', None)}")
    return arr, np.ones(arr.shape[1:], dtype=bool)


def _compared(result, reference, where):
    """The shadow terms (L, H, W) of ``result`` and ``reference`` and the (L, H, W) bool mask of
    the pairs both cover (and ``where`` selects); ValueError naming what does not fit."""
    a, cover_a = _shadow_and_cover(result, "result")
    b, cover_b = _shadow_and_cover(reference, "reference")
    if a.shape != b.shape:
        raise ValueError(f"result and reference: shadow shapes differ, {a.shape} vs {b.shape}; "
                         "render both from the same scene and resolution")
    mask = np.broadcast_to(cover_a & cover_b, a.shape)
    if where is not None:
        w = np.asarray(where, dtype=bool)
        try:
            mask = mask & np.broadcast_to(w, a.shape)
        except ValueError:
            raise ValueError(f"where: expected shape {a.shape[1:]} or {a.shape}, got {w.shape}") from None
    return a, b, mask


def score(result, reference, where=None):
    """Compare the shadows of ``result`` with those of ``reference``.

    Parameters
    ----------
    result, reference : core.Result or (L, H, W) float array
        Visibility S per light and pixel (``Result.shadow``); an (H, W)
        array is one light.  For Results only covered pixels (alpha > 0 in
        both) are compared; for arrays every pixel.
    where : (H, W) or (L, H, W) bool, optional
        Compare only these pixels (for example where the lights reach the
        surface, :func:`core.shadows.reach`), in addition to the coverage.

    Returns
    -------
    dict with
        fraction_differ : float, differing (pixel, light) pairs / compared pairs (0 if none)
        iou_shadowed : float, intersection over union of the shadowed pairs (1 if both have none)
        pixels : int, pixels compared for at least one light
        pairs : int, compared (pixel, light) pairs
        differ : int, differing pairs
        wrongly_lit : int, pairs lit in ``result`` but shadowed in ``reference``
        wrongly_shadowed : int, pairs shadowed in ``result`` but lit in ``reference``
        per_light : list of dicts with fraction_differ and iou_shadowed per light
    """
    a, b, mask = _compared(result, reference, where)
    shadow_a = (a < THRESHOLD) & mask
    shadow_b = (b < THRESHOLD) & mask

    def numbers(sa, sb, m):
        pairs = int(m.sum())
        wl = int((~sa & sb).sum())
        ws = int((sa & ~sb).sum())
        union = int((sa | sb).sum())
        inter = int((sa & sb).sum())
        return dict(fraction_differ=(wl + ws) / pairs if pairs else 0.0,
                    iou_shadowed=inter / union if union else 1.0,
                    pairs=pairs, differ=wl + ws, wrongly_lit=wl, wrongly_shadowed=ws)

    out = numbers(shadow_a, shadow_b, mask)
    out["pixels"] = int(mask.any(axis=0).sum()) if a.shape[0] else 0
    out["per_light"] = [
        {k: v for k, v in numbers(shadow_a[i], shadow_b[i], mask[i]).items()
         if k in ("fraction_differ", "iou_shadowed", "pairs")}
        for i in range(a.shape[0])]
    return out


SOFT_THRESHOLD = 0.1      # soft_score: a (pixel, light) pair differs when |S - S_ref| exceeds this


def soft_score(result, reference, where=None, threshold=SOFT_THRESHOLD):
    """Compare soft shadow terms S in [0, 1] with a reference's (normally the converged ray-traced S).

    ``result``, ``reference``, ``where``: as for :func:`score`.  Over the
    compared (pixel, light) pairs:

    - ``mean_abs_error``: the mean of |S - S_ref|;
    - ``fraction_over``: the fraction of pairs with |S - S_ref| > ``threshold`` (0.1);
    - ``mean_signed_error``: the mean of S - S_ref (< 0: too dark on the whole);
    - ``pairs``; and ``per_light``: the first two per light.

    Every figure is 0 when nothing is compared.
    """
    a, b, mask = _compared(result, reference, where)
    diff = a.astype(np.float64) - b.astype(np.float64)

    def numbers(d, m):
        n = int(m.sum())
        if n == 0:
            return dict(mean_abs_error=0.0, fraction_over=0.0, mean_signed_error=0.0, pairs=0)
        d = d[m]
        return dict(mean_abs_error=float(np.abs(d).mean()), fraction_over=float((np.abs(d) > threshold).mean()),
                    mean_signed_error=float(d.mean()), pairs=n)

    out = numbers(diff, mask)
    out["threshold"] = float(threshold)
    out["per_light"] = [{k: v for k, v in numbers(diff[i], mask[i]).items() if k in ("mean_abs_error", "fraction_over")}
                        for i in range(a.shape[0])]
    return out
