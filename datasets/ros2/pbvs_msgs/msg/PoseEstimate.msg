# What a pose estimator (after its filter) returned for one image. header.frame_id: the camera.
std_msgs/Header header
string estimator
# false: the estimator failed for this image; error says why and c_from_o is meaningless.
bool valid
# The object pose in the camera frame.
geometry_msgs/Pose c_from_o
# Row-major 6 x 6 covariance of a left perturbation in the camera frame, [translation; rotation];
# meaningful only when has_covariance.
bool has_covariance
float64[36] covariance
float64 reprojection_rms_px
uint32 iterations
string error
