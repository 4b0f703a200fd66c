"""case.json's fit_split and role: parsed and refused as documented, honoured by every
fit (the validate samples never enter), and measured by the held-out error."""

import json

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import idm_jax as I
from idm_jax import io
from idm_jax.diagnose._validate import validate_rmse
from idm_jax.fit import fit
from idm_jax.io import DataError, Recording


def _slow_record(seed=0, n=1201, T=6.0):
    """A 1 Hz fixed-body record of a Bouc-Wen PE with creep, integrated by scipy from
    its physics (x = d33 V - h + c), with red noise (AR(1)) of 5 nm."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, T, n)
    V = 140.0 * np.sin(2 * np.pi * 1.0 * t) * np.minimum(t / 0.5, 1.0)
    d33, a, b, g, k, tau = 2.1e-7, 0.4, 1.5e-3, 3e-4, 0.12, 0.25

    def Vf(s):
        return np.interp(s, t, V)

    def rhs(s, y):
        dv = (Vf(s + 1e-6) - Vf(s - 1e-6)) / 2e-6
        h, c = y
        return [a * d33 * dv - b * abs(dv) * h - g * dv * abs(h), (k * d33 * Vf(s) - c) / tau]

    y = solve_ivp(rhs, (0, T), [0.0, 0.0], t_eval=t, rtol=1e-10, atol=1e-16, max_step=2e-3).y
    e = np.zeros(n)
    w = rng.normal(0.0, 5e-9, n)
    for i in range(1, n):
        e[i] = 0.7 * e[i - 1] + w[i]
    x = d33 * V - y[0] + y[1] + 3e-7 + e
    return Recording(t=t, V=V, x=x, name="slow.csv", experiment="fixed_body")


def _case(tmp_path, recs, meta_extra=None, entries=None):
    d = tmp_path / "case"
    io.write_case(d, recs, description="test")
    meta = json.loads((d / "case.json").read_text())
    meta.update(meta_extra or {})
    for i, extra in (entries or {}).items():
        meta["recordings"][i].update(extra)
    (d / "case.json").write_text(json.dumps(meta))
    return d


def test_fit_split_and_role_are_read_per_case_and_per_recording(tmp_path):
    r = _slow_record()
    r2 = Recording(t=r.t, V=r.V, x=r.x, name="other.csv", experiment="fixed_body")
    r3 = Recording(t=r.t, V=r.V, x=r.x, name="check.csv", experiment="fixed_body")
    d = _case(
        tmp_path,
        [r, r2, r3],
        {"fit_split": {"fit": [1.0, 4.0], "validate": [4.0, 6.0]}},
        {
            1: {"fit_split": {"fit": [0.0, 2.0]}, "parameters": {"k_p": 3e7}},
            2: {"role": "validate"},
        },
    )
    c = io.read_case(d)
    a, b, v = c.recordings
    assert a.fit_window == (1.0, 4.0) and a.validate_window == (4.0, 6.0)
    assert a.fit_weights().sum() == np.sum((r.t >= 1.0) & (r.t < 4.0))
    assert a.validate_mask().sum() == np.sum(r.t >= 4.0)
    assert b.fit_window == (0.0, 2.0) and b.validate_window is None  # its own split wins
    assert not b.validate_mask().any() and b.parameters == {"k_p": 3e7}
    assert v.role == "validate" and v.fit_weights().sum() == 0 and v.validate_mask().all()
    # written back as read
    io.write_case(tmp_path / "again", c.recordings)
    back = io.read_case(tmp_path / "again").recordings
    assert [x.fit_window for x in back] == [x.fit_window for x in c.recordings]
    assert [x.role for x in back] == ["fit", "fit", "validate"]


@pytest.mark.parametrize(
    "meta, entry, match",
    [
        ({"fit_split": [1, 2]}, {}, "must be an object"),
        ({"fit_split": {"fit": [4.0, 1.0]}}, {}, "two increasing times"),
        ({"fit_split": {"train": [0.0, 1.0]}}, {}, "unknown key"),
        ({"fit_split": {"fit": [10.0, 20.0]}}, {}, "holds 0 sample"),
        ({}, {"role": "test"}, "role"),
        ({}, {"role": "validate"}, "nothing is left to fit"),
        ({}, {"parameters": {"spring": 1.0}}, "unknown symbol"),
        ({}, {"rig": "static"}, "rig"),
    ],
)
def test_a_bad_split_is_refused_with_the_fix(tmp_path, meta, entry, match):
    d = _case(tmp_path, [_slow_record()], meta, {0: entry})
    with pytest.raises(DataError, match=match):
        io.read_case(d)


def test_the_validate_samples_never_enter_a_fit(tmp_path):
    # the same record twice: clean, and with its validate window ruined; a fit of the
    # fit window must not see the difference, and the held-out error must
    clean = _slow_record()
    bad = Recording(
        t=clean.t, V=clean.V, x=clean.x.copy(), name="slow.csv", experiment="fixed_body"
    )
    bad.x[clean.t >= 4.0] += 2e-6
    free = ["d33", "alpha", "beta", "gamma"]
    start = I.IDMParams(d33=2.0e-7, alpha=0.35, beta=1.2e-3, gamma=2e-4)
    fits = []
    for rec in (clean, bad):
        rec.fit_window, rec.validate_window = (0.0, 4.0), (4.0, 6.0)
        rec.sensor_offset = "constant"
        assert I.rig_form(rec) == "quasi_static"
        fits.append(fit(start, [rec], free, max_steps=40, throw=False))
    for n in free:
        assert fits[0].values[n] == pytest.approx(fits[1].values[n], rel=1e-9)
    assert fits[0].n_data == np.sum(clean.t < 4.0)
    v_clean = validate_rmse(I.IDM(fits[0].model), [clean])
    v_bad = validate_rmse(I.IDM(fits[1].model), [bad])
    assert v_clean < 0.5e-6 and v_bad > v_clean + 1.5e-6
