"""Running a simulation: the run loop and its outputs, progress, memory and CPU planning, the benchmark."""
