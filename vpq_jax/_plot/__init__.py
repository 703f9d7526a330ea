"""Pictures: viewpoint spheres, searches and selections, camera paths (matplotlib, lazily)."""
