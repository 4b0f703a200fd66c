"""The score tests' probes solved as one vmapped batch (`predict_many`) are the probes
solved one model at a time (`predict`), and a probe whose solve fails is left out."""

import jax.numpy as jnp
import numpy as np

import idm_jax as I
from idm_jax import effects as E, synth
from idm_jax.diagnose._name import _super_model, _with_effect, probe_columns
from idm_jax.fit._problem import predict, predict_many

CANDIDATES = ("external_force", "sensor_gain", "amplifier_bandwidth")


def _recordings():
    p = I.IDMParams()
    w = I.waveforms.ellipse()
    return [
        synth.measure(I.IDM(p), w, 2, fs=20e3, seed=0, name="step.csv"),
        synth.measure(
            I.FixedBody(p), w, 2, fs=20e3, seed=1, experiment="fixed_body", name="rig.csv"
        ),
    ]


def test_a_batch_of_probes_is_the_probes_one_by_one():
    recs = _recordings()
    model = I.IDM(I.IDMParams(), ())
    sup = _super_model(model, CANDIDATES)
    models = [sup] + [
        _with_effect(sup, model, CANDIDATES, c, dict(E.get_effect(c).probe)) for c in CANDIDATES
    ]
    # a model whose solve cannot succeed (a NaN force on the main body) among them
    broken = _with_effect(sup, model, CANDIDATES, "external_force", {"F_ext": float("nan")})
    batch = predict_many(models + [broken], recs)
    assert batch[-1] is None
    for m, got in zip(models, batch):
        want = predict(m, recs)
        for a, b in zip(got, want):
            # the same solves; the batch's kernels round differently, and the adaptive
            # steps follow the last bits (measured: up to 0.05 nm)
            np.testing.assert_allclose(a, b, rtol=0, atol=1e-10)
    # the probes move the prediction (the columns are not all zero)
    assert all(np.max(np.abs(b[0] - batch[0][0])) > 1e-9 for b in batch[1:-1])


def test_probe_columns_are_finite_differences_to_each_probe():
    recs = _recordings()
    model = I.IDM(I.IDMParams(), ())
    cols = probe_columns(model, CANDIDATES, recs)
    base = np.concatenate(predict(_super_model(model, CANDIDATES), recs))
    for c in CANDIDATES:
        cls = E.get_effect(c)
        assert len(cols[c]) == 1 + len(cls.probe_shapes)  # the default shape first
        first = cols[c][0]
        assert first.shape == {}
        for j, field in enumerate(first.fields):
            val = float(cls.probe[field])
            sup = _super_model(model, CANDIDATES)
            p = np.concatenate(predict(_with_effect(sup, model, CANDIDATES, c, {field: val}), recs))
            # two predictions' rounding (each up to 0.1 nm) over the probe's size
            np.testing.assert_allclose(first.J[:, j], (p - base) / val, rtol=0, atol=2e-10 / val)
    assert jnp.all(jnp.isfinite(jnp.asarray(cols["sensor_gain"][0].J)))
