"""Searches on the soft model: minimisation, best view, n-view selection, VMI, verification."""
