"""Host utilities every layer may use: the compilation cache, machine facts, signals,
one compute thread per process."""
