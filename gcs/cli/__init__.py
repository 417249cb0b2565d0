"""The ground station's command line: argument parsing and printing; the work is in session, station, analysis."""
