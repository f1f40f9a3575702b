"""The AGV state machine (Lee & Seshia Fig. 4.13 with the spec's numbers) and its node."""
