"""The data layer: sources and the simulator, the tidy schema, cleaning (and its unit hints), the split by
flight, normalisation frames, the (trajectory, t) windows every predictor is scored on, and geodesy."""
