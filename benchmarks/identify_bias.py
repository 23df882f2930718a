"""Where the seeded study's common bias came from (docs/identification.md).

The problem of tests/test_identify.py (kt, βe, Coulomb friction from 1.5 s of the rig's model
under a PI) with the sensors' parts switched on one at a time:

    A  no sensor error (the measured channels exact, v from y)
    B  pressure noise and quantization only, four noise seeds
    C  the encoder's quantization only, two noise seeds (the same record: see the first line)
    D  the encoder's quantization only, the whole experiment moved by δ ~ U(0, 1 µm)
    E  as D, but y quantized after the run (the PI reads the exact y: no feedback of it)

Each line: the relative errors and z = (log estimate − log truth)/σ with σ from the 95 %
interval of ehss identify (the sensor bootstrap's; in D also the Newey–West sandwich's).

    python benchmarks/identify_bias.py [A|B|C|D|E ...]      (default: all)
"""

import math
import sys
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

import test_identify as T  # noqa: E402
from ehss.apps._identify import _quantize_ufunc, identify  # noqa: E402
from ehss.files._io import write_csv  # noqa: E402
from ehss.files._scenario import scenario_from_dict  # noqa: E402
from ehss.sim._simulate import simulate  # noqa: E402

NONE = {"seed": 1, "position_noise": 0.0, "position_resolution": 0.0, "pressure_noise": 0.0,
        "pressure_resolution": 0.0}
Q = 1e-6


def record(path, sensors, shift=0.0):
    """tests/test_identify.py's record, the experiment (reference and start) moved by shift."""
    d = T._base_dict()
    d["reference"] = {"expr": f"{shift!r} + " + d["reference"]["expr"]}
    d["initial"] = {"y": 0.1 + shift, "v": 0.0}
    d["true_plant"] = {**{k: v for k, v in d["plant"].items() if v is not None},
                       "kt": T.TRUTH["plant.kt"], "beta_e": T.TRUTH["plant.beta_e"]}
    d["friction"] = {**d["friction"], "coulomb": T.TRUTH["friction.coulomb"]}
    d["sensors"] = sensors
    res = simulate(scenario_from_dict(d), "C3")
    assert res.status == "ok"
    write_csv(res, path)
    return path


def fit_line(label, path, sensors, noise=None, sandwich=False):
    """One fit; z with the sensor bootstrap's intervals (and the sandwich's: ``sandwich``)."""
    d = T._base_dict()
    d["sensors"] = sensors
    fits = [identify([path], scenario_from_dict(d), T.KEYS,
                     columns="y=y_meas,P1=P1_meas,P2=P2_meas", noise=noise, bootstrap=b)
            for b in ((200, 0) if sandwich else (200,))]
    cells = []
    for k, v in T.TRUTH.items():
        zs = []
        for fit in fits:
            lo, hi = fit.ci95[k]
            zs.append(math.log(fits[0].values[k] / v) / ((math.log(hi) - math.log(lo)) / 3.92))
        cells.append(f"{k.split('.')[1]} {fits[0].values[k] / v - 1:+.2e} z {zs[0]:+.2f}"
                     + (f" (sandwich {zs[1]:+.2f})" if sandwich else ""))
    print(f"{label}: " + ", ".join(cells), flush=True)


def main(cases):
    tmp = Path(tempfile.mkdtemp())
    a = pd.read_csv(record(tmp / "s1.csv", {**T.SENSORS, "seed": 1}))
    b = pd.read_csv(record(tmp / "s2.csv", {**T.SENSORS, "seed": 2}))
    print("the rig's sensors, seeds 1 and 2: y_meas identical:",
          bool(np.array_equal(a["y_meas [m]"], b["y_meas [m]"])), "; u identical:",
          bool(np.array_equal(a["u [V]"], b["u [V]"])), "; P1_meas identical:",
          bool(np.array_equal(a["P1_meas [Pa]"], b["P1_meas [Pa]"])))
    f = tmp / "r.csv"
    if "A" in cases:
        fit_line("A no sensor error", record(f, NONE), NONE,
                 noise={"y": 1e-6, "P1": 1e4, "P2": 1e4})
    if "B" in cases:
        for s in (1, 2, 3, 4):
            sen = {**T.SENSORS, "seed": s, "position_resolution": 0.0}
            fit_line(f"B pressures only, seed {s}", record(f, sen), sen,
                     noise={"y": Q / math.sqrt(12)})
    yq = {**NONE, "position_resolution": Q}
    if "C" in cases:
        for s in (1, 2):
            sen = {**yq, "seed": s}
            fit_line(f"C encoder only, seed {s}", record(f, sen), sen,
                     noise={"P1": 1e4, "P2": 1e4})
    quantize = _quantize_ufunc()
    rng = np.random.default_rng(7)
    shifts = [float(x) for x in rng.uniform(0.0, Q, size=8)]
    if "D" in cases:
        for dl in shifts:
            fit_line(f"D encoder only, moved {dl * 1e6:.3f} µm", record(f, yq, dl), yq,
                     noise={"P1": 1e4, "P2": 1e4}, sandwich=True)
    if "E" in cases:
        for dl in shifts:
            df = pd.read_csv(record(f, NONE, dl))
            df["y_meas [m]"] = quantize(df["x1 [m]"].to_numpy(), Q)  # the rig's law
            df.to_csv(f, index=False, float_format="%.12g")
            fit_line(f"E encoder only, not fed back, moved {dl * 1e6:.3f} µm", f, yq,
                     noise={"P1": 1e4, "P2": 1e4})


if __name__ == "__main__":
    main(sys.argv[1:] or list("ABCDE"))
