"""Mesh emulation: every participant a host in its own network namespace, on an ns-3 802.11s
mesh whose links come from the project's radio model, plus the Earth-Moon link.

Only `ns3_mesh` (a process of its own) imports ns-3, an optional GPL-2.0 extra.
"""
