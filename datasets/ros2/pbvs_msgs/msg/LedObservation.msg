# The LEDs visible in one image. header.stamp: the exposure time; header.frame_id: the camera's
# optical frame (x right, y down, z forward). LEDs not visible are absent.
std_msgs/Header header
LedPoint[] points
