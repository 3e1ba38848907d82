"""The physical world, simulated: hitch, tractor, field surfaces and soil."""
