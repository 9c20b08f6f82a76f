"""The control laws: FBL Follow-the-Carrot (eq. 8-14), the PID (eq. 15), baseline outer laws, speed
limits."""
