"""The scheduling service (SS): the FCFS and EDF state machines and their nodes."""
