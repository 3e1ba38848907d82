"""On-line dry bulk density from draught, depth and moisture, and fixed-depth maps.

Modules, in the order of the job:

- :mod:`.model`      draught model family (Mouazen & Ramon) and its inversion to bulk density
- :mod:`.calibrate`  least-squares calibration against cores, standard errors, k-fold CV
- :mod:`.survey`     the survey on the twin: 2-D soil truth, lines driven by the closed loop, run log
- :mod:`.nmea`       GGA/RMC sentences written and parsed (pynmea2)
- :mod:`.georef`     UTM projection (pyproj), antenna-to-tine offset along the heading, GNSS gaps
- :mod:`.process`    a run log or CSV log to cleaned samples at the reference depth
- :mod:`.clean`      speed/depth gates, +-k SD trim, window thinning
- :mod:`.kriging`    variogram fit (GSTools) and moving-neighbourhood ordinary kriging with variance
- :mod:`.outputs`    GeoPackage, GeoTIFF, PNG, CSV
- :mod:`.mapping`    the whole chain from a log to the products
- :mod:`.study`      the paper's point: map error with and without depth control
- :mod:`.settings`   the compaction presets (``presets/compaction/*.toml``)
"""
