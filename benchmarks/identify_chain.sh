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
$PY - <<'PYEOF'
import json
print("| C1 gains | tuned on | status on the true rig | σ(e1) [m] | σ(e1), t ≥ 1 s [m] | max abs e1, t ≥ 1 s [m] |")
print("|---|---|---|---|---|---|")
rows = []
for name in ("nominal", "identified"):
    m = json.load(open(f"on-rig-{name}/metrics.json"))["controllers"]
    if name == "nominal":
        rows.append(("the rig's", "—", m["C1"]))
    rows.append((f"C1-{name}", {"nominal": "rig (nominal model, ±20 %)",
                                "identified": "id/identified.toml + id/uncertainty.toml"}[name],
                 m[f"C1-{name}"]))
for label, on, v in rows:
    def f(k):
        x = v.get(k)
        return "—" if x is None else f"{x:.4g}"
    print(f"| {label} | {on} | {v['status']} | {f('std_e1')} | {f('std_e1_after_1s')} | "
          f"{f('max_abs_e1_after_1s')} |")
PYEOF
