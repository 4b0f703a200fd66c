"""The figures of the reproduction (:mod:`idm_jax.reproduce`): Figs. 8a-d, 9a-d and the
literal Bouc-Wen values' run, as matplotlib figures or PNG files."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ._reproduce_setup import Reproduction

FIGURES = {
    "fig8a_voltage.png": "Fig. 8a: the designed (ellipse) input voltage",
    "fig8b_displacement_hysteresis.png": "Fig. 8b: x1 with and without hysteresis",
    "fig8c_hysteresis_loop.png": "Fig. 8c: piezoelectric force vs voltage (hysteresis loop)",
    "fig8d_friction_force.png": "Fig. 8d: Leuven friction force",
    "fig9a_forward_voltages.png": "Fig. 9a: forward ellipse and triangle voltages",
    "fig9b_forward_displacements.png": "Fig. 9b: forward displacements",
    "fig9c_backward_voltages.png": "Fig. 9c: backward ellipse and triangle voltages",
    "fig9d_backward_displacements.png": "Fig. 9d: backward displacements",
    "defect3_literal_bouc_wen.png": "Defect 3: x1 with the literal Bouc-Wen values",
}


def _figure(nrows: int = 1, ncols: int = 1, figsize=(5, 3.4)):
    """A standalone :class:`matplotlib.figure.Figure` (no pyplot, no backend switch)."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize, layout="tight")
    return fig, fig.subplots(nrows, ncols)


def figures(rep: Reproduction) -> dict:
    """The figures of :data:`FIGURES` as ``{file name: matplotlib.figure.Figure}``.

    The figures are not registered with pyplot (display one in a notebook by leaving it
    last in a cell, or save it with ``fig.savefig``); :func:`make_figures` writes them.
    """
    tr = rep.trajectories
    ms, um = 1e3, 1e6
    figs: dict = {}

    def save(fig, name):
        figs[name] = fig

    ef = tr[("chosen", "ellipse_forward")]
    t = np.asarray(ef.t)
    T = float(t[-1]) / rep.cycles
    one = t <= T * (1 + 1e-9)

    fig, ax = _figure()
    ax.plot(t[one] * ms, np.asarray(ef.V)[one], "b-")
    ax.plot([0.5], [0.0], "ko")
    ax.annotate("ellipse centre (0.5 ms, 0 V)", (0.5, 0), (0.8, 8))
    ax.set(xlabel="t [ms]", ylabel="V [V]", title="Fig. 8a: input voltage (ellipse)")
    ax.grid(alpha=0.3)
    save(fig, "fig8a_voltage.png")

    fig, ax = _figure()
    e0 = tr[("none", "ellipse_forward")]
    ax.plot(np.asarray(e0.t) * ms, np.asarray(e0.x1) * um, "k-", label="without hysteresis")
    ax.plot(t * ms, np.asarray(ef.x1) * um, "r--", label="with hysteresis")
    loss = rep.summary["hysteresis_displacement_loss_percent"]
    ax.set(xlabel="t [ms]", ylabel="x1 [um]", title=f"Fig. 8b: main body ({loss:.1f} % loss)")
    ax.legend()
    ax.grid(alpha=0.3)
    save(fig, "fig8b_displacement_hysteresis.png")

    p = rep.params["chosen"]
    last2 = t >= t[-1] - 2 * T - 1e-12
    V = np.asarray(ef.V)
    Fp_eff = np.asarray(ef.F_p) - float(p.k_p) * np.asarray(ef.h)
    fig, (ax, ax2) = _figure(1, 2, figsize=(8, 3.4))
    ax.plot(V[last2], np.asarray(ef.F_p)[last2], "k:", label=r"$F_p = k_p d_{33} V$")
    ax.plot(V[last2], Fp_eff[last2], "r-", label=r"$F_p - k_p h$")
    ax.set(xlabel="V [V]", ylabel="force [N]", title="Fig. 8c: PE force vs voltage")
    ax.legend()
    ax.grid(alpha=0.3)
    ax2.plot(V[last2], float(p.k_p) * np.asarray(ef.h)[last2], "r-")
    ax2.set(xlabel="V [V]", ylabel=r"$k_p h$ [N]", title="the force lost to hysteresis")
    ax2.grid(alpha=0.3)
    save(fig, "fig8c_hysteresis_loop.png")

    fig, ax = _figure()
    ax.plot(t[last2] * ms, np.asarray(ef.F_f)[last2], "b-", lw=0.8)
    ax.axhline(float(p.F_s), color="k", ls=":", lw=0.8)
    ax.axhline(-float(p.F_s), color="k", ls=":", lw=0.8, label=r"$\pm F_s$")
    ax.set(xlabel="t [ms]", ylabel="F_f [N]", title="Fig. 8d: Leuven friction force")
    ax.legend()
    ax.grid(alpha=0.3)
    save(fig, "fig8d_friction_force.png")

    for direction, (fa, fb) in {"forward": ("9a", "9b"), "backward": ("9c", "9d")}.items():
        e = tr[("chosen", f"ellipse_{direction}")]
        r = tr[("chosen", f"triangle_{direction}")]
        te = np.asarray(e.t)
        fig, ax = _figure()
        ax.plot(te[one] * ms, np.asarray(e.V)[one], "b-", label="ellipse")
        ax.plot(te[one] * ms, np.asarray(r.V)[one], "g--", label="triangle")
        ax.set(xlabel="t [ms]", ylabel="V [V]", title=f"Fig. {fa}: {direction} drives")
        ax.legend()
        ax.grid(alpha=0.3)
        save(fig, f"fig{fa}_{direction}_voltages.png")

        fig, ax = _figure()
        se = rep.summary["step_per_cycle_um"][f"ellipse_{direction}"]
        sr = rep.summary["step_per_cycle_um"][f"triangle_{direction}"]
        ax.plot(te * ms, np.asarray(e.x1) * um, "b-", label=f"ellipse ({se:+.3f} um/cycle)")
        ax.plot(te * ms, np.asarray(r.x1) * um, "g--", label=f"triangle ({sr:+.3f} um/cycle)")
        ax.set(xlabel="t [ms]", ylabel="x1 [um]", title=f"Fig. {fb}: {direction} displacements")
        ax.legend()
        ax.grid(alpha=0.3)
        save(fig, f"fig{fb}_{direction}_displacements.png")

    fig, ax = _figure()
    tl = tr[("literal", "ellipse_forward")]
    ax.plot(np.asarray(e0.t) * ms, np.asarray(e0.x1) * um, "k-", label="no hysteresis")
    ax.plot(t * ms, np.asarray(ef.x1) * um, "r--", label="chosen (9.4 % loss)")
    ax.plot(
        np.asarray(tl.t) * ms,
        np.asarray(tl.x1) * um,
        "m-.",
        label="literal alpha=10, beta=-gamma=0.06",
    )
    ax.set(xlabel="t [ms]", ylabel="x1 [um]", title="Defect 3: literal Bouc-Wen values")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    save(fig, "defect3_literal_bouc_wen.png")
    return figs


def make_figures(rep: Reproduction, out_dir) -> list[Path]:
    """Write the PNGs of :data:`FIGURES` into `out_dir`; returns their paths."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    for name, fig in figures(rep).items():
        path = out_dir / name
        fig.savefig(path, dpi=110)
        written.append(path)
    return written
