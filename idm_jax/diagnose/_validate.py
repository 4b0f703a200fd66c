"""Held-out errors: a fitted model predicted over the validate windows and recordings."""

from __future__ import annotations

import numpy as np

from .._multistart import IDENTIFY_CONFIG
from ..fit._problem import offset_basis, predict


def has_validation(recordings) -> bool:
    """Whether any recording has samples to validate on (``fit_split`` or ``role``)."""
    return any(r.validate_mask().any() for r in recordings)


def validation_errors(model, recordings, config=IDENTIFY_CONFIG) -> dict[str, np.ndarray] | None:
    """Prediction errors [m] on every recording's validate samples (name -> array).

    The model runs over each whole record, driven by its ``V``; the sensor's zero (the
    recording's ``sensor_offset``: constant or drift) is solved on the samples the fit
    saw and carried over to the validate ones, or, for a ``role: validate`` record that
    no fit saw, on that record itself (the zero is the sensor's, not the model's).
    None when the model cannot be simulated.
    """
    recs = [r for r in recordings if r.validate_mask().any()]
    preds = predict(model, recs, config=config)
    if preds is None:
        return None
    out = {}
    for rec, pred in zip(recs, preds):
        e = np.asarray(pred, float) - np.asarray(rec.x, float)
        if rec.sensor_offset != "none":
            ts = np.asarray(rec.t - rec.t[0], float)
            B = np.asarray(offset_basis(np.ones(len(rec)), ts, rec.sensor_offset)).T
            seen = rec.fit_weights() > 0
            seen = seen if seen.any() else np.ones(len(rec), bool)
            c, *_ = np.linalg.lstsq(B[seen], e[seen], rcond=None)
            e = e - B @ c
        out[rec.name] = e[rec.validate_mask()]
    return out


def validate_rmse(model, recordings, config=IDENTIFY_CONFIG) -> float | None:
    """RMS prediction error [m] over all validate samples (None: nothing to validate
    on, or the model cannot be simulated)."""
    errs = validation_errors(model, recordings, config)
    if not errs:
        return None
    e = np.concatenate(list(errs.values()))
    return float(np.sqrt(np.mean(e**2)))


def validate_by_recording(model, recordings, config=IDENTIFY_CONFIG) -> dict[str, float]:
    """RMS prediction error [m] of every recording that has validate samples."""
    errs = validation_errors(model, recordings, config) or {}
    return {k: float(np.sqrt(np.mean(e**2))) for k, e in errs.items()}
