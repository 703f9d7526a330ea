"""The differentiable soft visibility model: geometry, occlusion masks, evaluation backends."""
