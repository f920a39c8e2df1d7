"""The layer below flight and simulation: frames, the vehicle's parameters and command,
the plant interface and the disturbance laws.  Both ``ccgmpc.flight`` and
``ccgmpc.sim`` import it; it imports neither."""
