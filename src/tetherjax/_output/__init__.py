"""Pictures: stability maps."""
