"""The scenes and rigs that ship with viewpoint: room maps (``*.toml``) and, a folder down, rigs (``rigs/*.rig.toml``).

A package only so that the files install with the code; ``core.scene.SCENES_DIR`` finds them through
``importlib.resources``, in a checkout and in an installed wheel alike.
"""
