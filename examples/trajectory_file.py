"""A reference from a file of samples, against the same reference written as an expression.

Samples the paper's reference (59) every `h` seconds into traj.csv (columns t, x1d), loads a
scenario whose [reference] is that file (a quintic spline, docs/scenarios.md), prints the
spline's error on x1d and its three derivatives, then runs C1 from the file and from the
expression.  With noisy samples it compares interpolation with the smoothing spline.
Run: python examples/trajectory_file.py
"""

import tempfile
from pathlib import Path

import numpy as np

import ehss

REF = "0.02 + (0.1 - 0.1*sin(0.5*t))*(1 - exp(-0.01*t**3))"
paper = ehss.load_scenario("paper")
exact = ehss.parse_expression(REF)
tf = np.linspace(0.5, 19.5, 20001)  # where the errors are measured, s


def with_reference(reference: dict, directory: Path) -> ehss.Scenario:
    data = {**paper.to_dict(), "reference": reference, "controllers": {
        "C1": paper.to_dict()["controllers"]["C1"]}}
    return ehss.scenario_from_dict(data, base_dir=directory)


def errors(sc: ehss.Scenario) -> str:
    ref = sc.reference_expression
    return ", ".join(f"{np.max(np.abs(ref(tf, k) - exact(tf, k))):.2e}" for k in range(4))


with tempfile.TemporaryDirectory() as tmp:
    d = Path(tmp)
    for h in (0.02, 0.01):
        t = np.arange(0.0, 20.0 + h / 2, h)
        np.savetxt(d / "traj.csv", np.column_stack([t, exact(t)]), delimiter=",",
                   header="t,x1d", comments="", fmt="%.17g")
        sc = with_reference({"file": "traj.csv"}, d)
        print(f"h = {h:g} s: max error of x1d, its 1st, 2nd, 3rd derivative: {errors(sc)} "
              "(m, m/s, m/s², m/s³)")
    r_file = ehss.simulate(sc, "C1")
    r_expr = ehss.simulate(paper, "C1")
    print(f"C1, 20 s: sigma(e1) from the file {r_file.metrics['std_e1']:.6e} m, from the "
          f"expression {r_expr.metrics['std_e1']:.6e} m; largest difference of e1 "
          f"{np.max(np.abs(r_file.error - r_expr.error)):.1e} m")
    noise = 1e-6  # m, a position sensor's noise
    rng = np.random.default_rng(12)
    np.savetxt(d / "noisy.csv", np.column_stack([t, exact(t) + rng.normal(0, noise, t.size)]),
               delimiter=",", header="t,x1d", comments="", fmt="%.17g")
    for sm in (0.0, noise):
        sc = with_reference({"file": "noisy.csv", "smoothing": sm}, d)
        print(f"noisy samples (1e-6 m), smoothing = {sm:g} m: errors {errors(sc)}")
