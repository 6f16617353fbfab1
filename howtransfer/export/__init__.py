"""Export helpers that are pure numpy: DP3 point clouds from depth images."""

from howtransfer.export.pointcloud import (
    DepthView,
    crop_to_box,
    dp3_point_cloud,
    farthest_point_sample,
    fuse_views,
    pad_points,
    unproject_depth,
)

__all__ = ["DepthView", "crop_to_box", "dp3_point_cloud", "farthest_point_sample", "fuse_views", "pad_points",
           "unproject_depth"]
