"""sitl: a fleet of simulated ArduCopter-like MAVLink vehicles stepped in one process."""
