"""Foxglove WebSocket bridge to the running flexhinge graph."""
