"""Motion analysis: key-pose segmentation, the node distance, the motion graph."""
