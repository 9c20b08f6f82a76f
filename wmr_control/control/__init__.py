"""The control laws: FBL Follow-the-Carrot (eq. 8-14), the PID (eq. 15), baseline outer laws, speed
limits."""

# The outer laws' names (``outer_laws.CONTROLLERS``'s keys, tested equal): what the command line
# offers before the laws load.
CONTROLLER_NAMES = ("carrot", "fbl", "kanayama", "pure_pursuit")
