"""The browser operator console (viser): ``serve`` is what ``viewpoint console`` runs.

Modules: ``app`` (the Console: server, shared scene, updater thread), ``panel`` (each tab's controls), ``layers``
(ground images, meshes, overlays as plain arrays), ``status`` (the status block), ``scenefile`` (saving edited maps),
``security`` (share-tunnel refusal, loopback default, control token).
"""

from app.console.app import Console, serve

__all__ = ["Console", "serve"]
