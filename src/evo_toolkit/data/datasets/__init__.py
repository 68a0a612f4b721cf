"""Torch datasets yielding the common sample dict (see evo_toolkit.data)."""
