"""Track geometry: the closed centreline the AGV follows, and the places on it."""
