"""Drive C1 sample by sample, as a real-time loop would, against ehss's plant.

On a rig, replace the plant step by reading the sensors (y, P1, P2) and writing u to the valve.
Run: python examples/realtime_loop.py
"""

import dataclasses

import ehss

sc = ehss.load_scenario("paper")
sc = dataclasses.replace(sc, simulation=dataclasses.replace(sc.simulation, duration=2.0))
ctrl = ehss.RealTimeController(sc, "C1")
delta1, delta2 = sc.disturbance_expressions  # Δ1(t) [N], Δ2(t) [N/s]
state = sc.initial_state()  # (y, v, P1, P2)
Ts = ctrl.Ts
n = sc.simulation.n_control
for k in range(n + 1):
    t = k * Ts
    y, v, P1, P2 = state
    u = ctrl.step(t, y, P1, P2)  # measurements in, valve input (V) out
    if k == n:
        break
    times = (t, t + Ts / 2, t + Ts)
    state = sc.plant.rk4_step(state, u, Ts, tuple(delta1(times)), tuple(delta2(times)))
xd = sc.reference_expression(n * Ts)
print(f"after {n * Ts:g} s: y = {state[0]:.6f} m, reference {xd:.6f} m, "
      f"e1 = {state[0] - xd:.3e} m, status {ctrl.status}")

# A sensor dropout: the controller refuses the sample, returns its safe output (0 V) and says
# why; it stays in the fault state, its observers untouched, until reset().
u = ctrl.step(n * Ts, float("nan"), state[2], state[3])
print(f"u = {u:g} V, status {ctrl.status}: {ctrl.message}")
ctrl.reset()
