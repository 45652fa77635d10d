"""storage package of scene3d."""
