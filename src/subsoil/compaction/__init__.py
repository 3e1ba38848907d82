"""On-line dry bulk density from draught, depth and moisture, and fixed-depth maps."""
