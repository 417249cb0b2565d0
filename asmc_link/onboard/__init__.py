"""The controller process (``asmc-controller``): the onboard autopilot. Estimation, control, mixer, flight
states and failsafes at the core (no I/O); the HIL link toward the simulator and the MAVLink links toward the
ground at the edges."""
