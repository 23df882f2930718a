#!/bin/bash
# The chain of issue 17 (docs/identification.md, "The chain"): design -> run the "rig" ->
# identify -> tune C1 on identified.toml with uncertainty.toml -> the tuned C1 on the true rig,
# against C1 tuned with the same budget on the nominal, unidentified rig.
#
#   mkdir WORK && cd WORK && bash PATH/TO/benchmarks/identify_chain.sh
#
# EHSS, PYTHON: the commands (default ehss, python); TRIALS, SAMPLES: the tuning budget
# (default 30 trials of 8 cases, 16 held-out cases).  The "rig" is the bundled rig with true
# kt 1.15e-8, βe 8e8, Ct 2e-12, B 100, Coulomb 120 N, static 180 N, valve ω 550 rad/s.
set -euo pipefail
E=${EHSS:-ehss}
PY=${PYTHON:-python}
TRIALS=${TRIALS:-30}
SAMPLES=${SAMPLES:-8}
$E identify design rig --out des --duration 10
$PY - <<'PYEOF'
import tomllib, tomli_w
from importlib import resources
truth = {"kt": 1.15e-8, "beta_e": 8.0e8, "Ct": 2e-12, "B": 100.0}
fr = {"coulomb": 120.0, "static": 180.0}
for src, dst in (("des/design.toml", "des/truth.toml"), (None, "des/truth-rig.toml")):
    text = open(src).read() if src else (resources.files("ehss") / "scenarios" / "rig.toml").read_text()
    d = tomllib.loads(text)
    d["true_plant"] = {**d.get("true_plant", {}), **truth}
    d["friction"] = {**d["friction"], **fr}
    d["valve"] = {**d["valve"], "omega": 550.0}
    if dst.endswith("truth-rig.toml"):
        d["name"] = "rig-truth"
        d["description"] = "the bundled rig with the true values of the identification chain"
    open(dst, "w").write(tomli_w.dumps(d))
PYEOF
$E run des/truth.toml -c C3 --out run1
$E identify run1/C3.csv --scenario des/design.toml \
    --estimate plant.kt,plant.beta_e,plant.Ct,plant.B,friction.coulomb,friction.static,valve.omega \
    --columns y=y_meas,P1=P1_meas,P2=P2_meas --apply-to rig --out id
$E tune id/identified.toml -c C1 --campaign id/uncertainty.toml --trials $TRIALS --samples $SAMPLES \
    --holdout-samples 16 --workers 0 --seed 0 --out tune-identified
$E tune rig -c C1 --trials $TRIALS --samples $SAMPLES --holdout-samples 16 --workers 0 --seed 0 \
    --out tune-nominal
$PY - <<'PYEOF'
import tomllib, tomli_w
rig = tomllib.loads(open("des/truth-rig.toml").read())
for name in ("identified", "nominal"):
    best = tomllib.loads(open(f"tune-{name}/best.toml").read())
    d = dict(rig)
    d["controllers"] = {"C1": rig["controllers"]["C1"], f"C1-{name}": best["controllers"]["C1"]}
    d["name"] = f"rig-truth-{name}"
    open(f"des/truth-rig-{name}.toml", "w").write(tomli_w.dumps(d))
PYEOF
for name in identified nominal; do
  $E run des/truth-rig-$name.toml --out on-rig-$name --no-csv
done
# the same gains on the true rig with other sensor seeds (the noise and encoder phase of a run)
$PY - <<'PYEOF'
import tomllib, tomli_w
for name in ("identified", "nominal"):
    d = tomllib.loads(open(f"des/truth-rig-{name}.toml").read())
    for seed in range(1, 6):
        d["sensors"] = {**d.get("sensors", {}), "seed": seed}
        d["name"] = f"rig-truth-{name}-seed{seed}"
        open(f"des/truth-rig-{name}-seed{seed}.toml", "w").write(tomli_w.dumps(d))
PYEOF
for name in identified nominal; do
  for seed in 1 2 3 4 5; do
    $E run des/truth-rig-$name-seed$seed.toml --out on-rig-$name-seed$seed --no-csv > /dev/null
  done
done
$PY - <<'PYEOF'
import json
import numpy as np
print("| C1 gains | status on the true rig | σ(e1) [m] | σ(e1), t ≥ 1 s [m] | max abs e1, t ≥ 1 s [m] |"
      " σ(e1) over 5 sensor seeds [m] | max abs e1, t ≥ 1 s, over 5 seeds [m] |")
print("|---|---|---|---|---|---|---|")
def f(x):
    return "—" if x is None else f"{x:.4g}"
for label, name, key in (("the rig's own", "nominal", "C1"),
                         ("tuned on the nominal rig", "nominal", "C1-nominal"),
                         ("tuned on identified.toml", "identified", "C1-identified")):
    v = json.load(open(f"on-rig-{name}/metrics.json"))["controllers"][key]
    seeds = [json.load(open(f"on-rig-{name}-seed{s}/metrics.json"))["controllers"][key]
             for s in range(1, 6)]
    def span(k):
        x = [r.get(k) for r in seeds]
        if any(y is None for y in x):
            return "—"
        return f"{min(x):.4g} … {max(x):.4g} (mean {np.mean(x):.4g})"
    print(f"| {label} | {v['status']} | {f(v.get('std_e1'))} | {f(v.get('std_e1_after_1s'))} | "
          f"{f(v.get('max_abs_e1_after_1s'))} | {span('std_e1')} | {span('max_abs_e1_after_1s')} |")
PYEOF
