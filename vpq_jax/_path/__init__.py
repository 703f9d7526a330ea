"""Camera paths: tours, the path objective and its terms, orientation, exact re-scoring."""
