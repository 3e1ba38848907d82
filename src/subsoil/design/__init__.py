"""Controller design by root locus: specs, P, lead, PID, PID with filtered D, discretisation."""
