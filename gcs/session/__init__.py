"""Flight sessions: the child processes of fly and sim, and the same flight loop in one process."""
