"""The model's physics on the Python side: GS4 parameters, materials, heat, time step, rheometer, the model."""
