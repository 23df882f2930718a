"""``ehss freq``: the closed loop's frequency response (docs/frequency-response.md).

Part of the apps layer (it may import every layer below: base, inputs, model, control, files,
sim).  ``_linear`` linearises the one-sample map of the compiled closed loop at an operating
point (the prediction), ``_measure`` excites the nonlinear sampled-data simulation with small
sines and reads the response by a DFT over whole periods, ``_report`` writes the CSV, the
summary JSON and the Bode plot.
"""
