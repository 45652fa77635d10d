"""scene3d CLI commands; each module registers on flows.app.app."""
