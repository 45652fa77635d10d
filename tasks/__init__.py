"""tasks package of scene3d."""
