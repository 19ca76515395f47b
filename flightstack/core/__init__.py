"""Pure, shared core of the vehicle: parameters, layouts, frames, dynamics, geometry, codec.

Nothing in this package opens a socket, starts a thread or reads a clock; the world loader and
the parameter loader read files only when asked.
"""
