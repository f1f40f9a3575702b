"""The APDS lifecycle manager: ordered bring-up, algorithm switches, a heartbeat."""
