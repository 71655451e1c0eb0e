"""Boat models (one dynamics signature for all) and the offline simulator, one boat or a batch."""
