"""Image alignment, below tracking and the graph: image pyramids, dense RGB-D odometry
(the compiled Gauss-Newton loop), ORB features with RANSAC PnP, and a frame's depth as
slam uses it (measured, a dynamic mask's pixels 0)."""
