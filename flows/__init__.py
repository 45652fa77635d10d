"""flows package of scene3d."""
