"""The closed loop: a filter, an action strategy and a world, step after step.

:mod:`mechppl.simulation.loop` runs the whole loop inside one ``jit`` (a pure world: the
kinematic simulator); :mod:`mechppl.simulation.host_loop` drives a host-side world (MuJoCo)
from Python with the filter and the strategy still jitted. This layer sits above
``inference`` and the strategies (``mechppl.actions``) and below ``analysis``, which runs
loops for its studies of model quality (``docs/architecture.md``).
"""
