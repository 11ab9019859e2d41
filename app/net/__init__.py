"""Nodes over Zenoh: camera and robot nodes on other hosts, and the pipeline's remote twins of them.

The app layer's network package (threads and sockets live here, never in ``core``). ``keys`` names every key
expression; ``envelope`` seals and opens every message (HMAC-SHA256 with the site's key, sequence, timestamps);
``session`` builds the Zenoh configuration (peer mode, explicit endpoints, no multicast scouting) and the ``Bus``
every node publishes and subscribes through; ``robot`` and ``camera`` are the two nodes and their twins behind the
pipeline's own protocols (``drivers.robot.Robot``, ``app.pipeline.BearingSource``). ``eclipse-zenoh`` is an
optional extra (``pip install '.[zenoh]'``): only ``session`` imports it, and only when a session is opened.
See docs/architecture.md, "Nodes over Zenoh".
"""
