"""Adapters between `mifkit.Tracker` and other libraries' detection types (optional extras)."""
