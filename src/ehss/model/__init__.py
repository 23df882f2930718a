"""The plant: the paper's servo-valve and cylinder model (1)-(12) (``_plant``) and the test rig's
effects on the true plant (``_rig``: spool, dead band, friction, end stops, cavitation,
sensors), as compiled functions and frozen parameter sets.

It imports only the base modules, ``ehss.inputs`` and its own modules; never a controller,
the simulator or a file format.  Its modules are private; the public API is ``ehss``.
"""
