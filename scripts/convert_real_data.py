"""Convert the measured piezo hysteresis records in ../shared/data/real/ to cases.

    python scripts/convert_real_data.py [--src ../shared/data/real] [--out data/real] [--force]

Writes data/real/<case>/ with case.json, the recordings (columns t [s], V [V], x [m])
and PROVENANCE.md (the source's provenance, copied, plus what this script did). The
sources are read, never written. Both records are `fixed_body` experiments in the case format's
sense: x is the actuator's own displacement, there is no sliding body.

- piezo_actuator_150V_1Hz_sindy: hysteresis_v_150_1hz_clean.csv (5 kHz, 10 s). Kept from
  3.0 s (the drive starts at 3.257 s; 0.25 s of rest stay in the record), decimated
  by 5 to 1 kHz (every 5th sample; the drive is a 1 Hz sine, the displacement is smooth
  at this scale). x: micrometres -> metres, unchanged otherwise (its -1.7 um rest
  offset is kept: the fits solve for the sensor's zero). The time axis is the source's,
  and ``fit_split`` is the source model's protocol: fit 7-9 s, validate 9-10 s.
- piezo_micromanipulator_dbo: Model_Vi_Do.csv (identification record) and
  Test_Vi_Do_Di.csv (a second record with an inverse-compensated drive), 200 Hz, kept
  whole. V is the amplifier *input* (0..3.6 V; the gain to the piezo is not
  documented), so a fitted d33 is in metres per input volt. x: the capacitive sensor
  (um) minus the mid-range of the identification record (-98.35 um; the sensor reads an
  absolute gap), in metres, so that the record sits inside +-25 um. The record starts
  mid-sine with an unknown hysteresis state, so the fit part begins at 2 s. The second
  record (an inverse-compensated drive) has ``role: validate``: never fitted.
- paper_friction_stickslip_enslyon: a spring-slider (paper on paper, slider 30.7 g) at
  three springs (168, 1002, 2254 N/m) and three drive velocities (42, 1100,
  4300 um/s), spring force at 2 kHz. ``spring_slider`` recordings (columns t [s], F [N]):
  F = Fnorm m g with g = 9.81 m/s^2, the first 5 s of each record (10 000 samples; of
  the 42 um/s records, whose slips come every 1-3 s, the first 10 s), t on the source's
  axis. The k = 168 and 1002 N/m records at 42 and 1100 um/s are fitted; the other five
  (the third spring, the fastest drive) have ``role: validate``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from idm_jax.io import Recording, write_case  # noqa: E402


def convert_sindy(src: Path, out: Path, force: bool):
    a = np.loadtxt(src / "hysteresis_v_150_1hz_clean.csv", delimiter=",", skiprows=1)
    t, x_um, V = a.T
    keep = t >= 3.0
    t, x_um, V = t[keep][::5], x_um[keep][::5], V[keep][::5]
    rec = Recording(
        t=t,
        V=V,
        x=x_um * 1e-6,
        name="actuator_150V_1Hz.csv",
        experiment="fixed_body",
        comments=[
            "source: github.com/chandratue/SmartHysteresis @ e7672dab, "
            "Data/hysteresis_v_150_1hz.csv (MIT); see PROVENANCE.md",
            "converted by scripts/convert_real_data.py: t >= 3.0 s, every 5th sample "
            "(5 kHz -> 1 kHz), t on the source's axis, x um -> m",
        ],
    )
    write_case(
        out,
        [rec],
        overwrite=force,
        description="Real piezo actuator, +-150 V 1 Hz sine (Chandra et al. 2023, "
        "SmartHysteresis). x is the actuator displacement: a fixed_body "
        "record with no mechanism around it.",
        extra_meta={
            "source": "../shared/data/real/piezo_actuator_150V_1Hz_sindy",
            # the protocol of the source's own model (Chandra et al., Exp6_Real_Piezo.py)
            "fit_split": {"fit": [7.0, 9.0], "validate": [9.0, 10.0]},
        },
    )
    return [rec]


def convert_dbo(src: Path, out: Path, force: bool):
    m = np.genfromtxt(src / "Model_Vi_Do.csv", delimiter=",", skip_header=1)
    s = np.genfromtxt(src / "Test_Vi_Do_Di.csv", delimiter=",", skip_header=1)
    offset = 0.5 * float(np.max(m[:, 5]) + np.min(m[:, 5]))  # mid-range of the record
    recs = []
    for arr, name, what in (
        (m, "model_Vi_Do.csv", "Model_Vi_Do.dat (identification record)"),
        (s, "test_Vi_Do_Di.csv", "Test_Vi_Do_Di.dat (compensated drive)"),
    ):
        recs.append(
            Recording(
                t=arr[:, 0],
                V=arr[:, 1],
                x=(arr[:, 5] - offset) * 1e-6,
                name=name,
                experiment="fixed_body",
                comments=[
                    f"source: github.com/yan9a/DiscreteBacklashOperator @ 79fd060d, {what} "
                    "(MIT); see PROVENANCE.md",
                    "V = amplifier input [V] (0..3.6 V, gain to the piezo undocumented); "
                    f"x = (sensor um + {-offset:.4f}) * 1e-6 m; t = n / 200 Hz",
                ],
            )
        )
    recs[1].role = "validate"  # the compensated drive: predicted with the model's values
    write_case(
        out,
        recs,
        overwrite=force,
        description="Real piezo-actuated micromanipulator flexure (Aye & Ang 2018, "
        "DiscreteBacklashOperator), 1 Hz drive at 200 Hz sampling. V is the "
        "amplifier input, so d33 is per input volt.",
        extra_meta={
            "source": "../shared/data/real/piezo_micromanipulator_dbo",
            "x_offset_removed_m": offset * 1e-6,
            "fit_split": {"fit": [2.0, 20.0], "validate": [20.0, 40.2]},
        },
    )
    return recs


def convert_enslyon(src: Path, out: Path, force: bool):
    import scipy.io

    m = 0.0307  # kg, the slider (the source's ex1.m)
    recs = []
    for k in (168, 1002, 2254):
        for v in (42, 1100, 4300):
            d = scipy.io.loadmat(src / f"k{k}Nm_v{v}.mat")
            t, Fn = d["t"].ravel(), d["Fnorm"].ravel()
            keep = t < t[0] + (10.0 if v == 42 else 5.0)
            rec = Recording(
                t=t[keep],
                V=np.zeros(int(keep.sum())),
                x=np.zeros(int(keep.sum())),
                name=f"k{k}_v{v}.csv",
                experiment="spring_slider",
                extra={"F": Fn[keep] * m * 9.81},
                comments=[
                    "source: github.com/npusteln/stickslip @ 84acb981, "
                    f"data_raw/k{k}Nm_v{v}.mat (CeCILL-B); see PROVENANCE.md",
                    "converted by scripts/convert_real_data.py: F = Fnorm * 0.0307 kg * "
                    "9.81 m/s^2, the record's first seconds, t on the source's axis",
                ],
            )
            rec.parameters = {"k_spring": float(k), "v_drive": v / 1e6}
            if k == 2254 or v == 4300:
                rec.role = "validate"
            recs.append(rec)
    write_case(
        out,
        recs,
        overwrite=force,
        description="Real spring-slider stick-slip, paper on paper (Colas et al. 2019, "
        "ENS de Lyon): the spring force for three springs and three drive velocities.",
        parameters={"m_slider": m, "N": m * 9.81},
        extra_meta={"source": "../shared/data/real/paper_friction_stickslip_enslyon"},
    )
    return recs


CASES = {
    "piezo_actuator_150V_1Hz_sindy": convert_sindy,
    "piezo_micromanipulator_dbo": convert_dbo,
    "paper_friction_stickslip_enslyon": convert_enslyon,
}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--src", type=Path, default=ROOT.parent / "shared" / "data" / "real")
    ap.add_argument("--out", type=Path, default=ROOT / "data" / "real")
    ap.add_argument("--force", action="store_true", help="replace existing converted cases")
    ap.add_argument("--only", default=None, help="convert this case only")
    args = ap.parse_args(argv)
    for name, conv in CASES.items():
        if args.only and name != args.only:
            continue
        src, out = args.src / name, args.out / name
        if not src.is_dir():
            print(f"skip {name}: {src} not found")
            continue
        if out.resolve() == src.resolve():
            raise SystemExit("refusing to write into the source folder")
        recs = conv(src, out, args.force)
        prov = out / "PROVENANCE.md"
        if prov.exists() and not args.force:
            raise SystemExit(f"{prov} exists: pass --force to replace it")
        text = (src / "PROVENANCE.md").read_text()
        conv_doc = conv.__name__
        prov.write_text(
            f"# {name} (converted)\n\nConverted to the case format of docs/data-formats.md by "
            f"`scripts/convert_real_data.py` ({conv_doc}); see that script's docstring for "
            f"exactly what was kept, decimated and rescaled. The source's provenance "
            f"follows, unchanged.\n\n---\n\n{text}"
        )
        size = sum(f.stat().st_size for f in out.iterdir())
        print(
            f"wrote {out}: {', '.join(f'{r.name} ({len(r)} samples)' for r in recs)}, "
            f"{size / 1e6:.2f} MB"
        )


if __name__ == "__main__":
    main()
