"""Generic FMU participant (FMI 2.0 / 3.0 Co-Simulation through fmpy) and its benchmark."""
