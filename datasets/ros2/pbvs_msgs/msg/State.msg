# The visual-servoing state X = (x, y) of cd_from_c = cd_from_o * inverse(c_from_o):
# x the translation (metres), y = vee((R^T - R) / 2).
std_msgs/Header header
geometry_msgs/Vector3 x
geometry_msgs/Vector3 y
