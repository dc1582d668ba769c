# The LED target model: each LED's position in the object frame (header.frame_id), metres.
# An LED's id is its index in points.
std_msgs/Header header
geometry_msgs/Point[] points
