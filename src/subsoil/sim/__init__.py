"""The fixed-step closed-loop simulator, its scenarios and the depth metrics."""
