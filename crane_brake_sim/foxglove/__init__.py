"""The node as a Foxglove WebSocket server (``foxglove.enabled``; off by default).

:mod:`.parameters` declares the node parameters and imports nothing heavy; :mod:`.schemas`
builds the channel and service schemas from the installed ``.msg``/``.srv`` files (as the MCAP
files carry them); :mod:`.commands` turns what a Foxglove client publishes into the node's
commands; :mod:`.server` runs the server (the ``foxglove-sdk`` package, imported only when
enabled) and mirrors every message the node publishes onto it. See docs/foxglove.md.
"""
