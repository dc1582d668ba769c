# One LED's image point: the centroid of its blob in pixels, origin at the top-left corner of
# the image the camera's CameraInfo describes, u to the right, v down.
int32 UNLABELED=-1
# The LED's index in the target model (pbvs_msgs/LedTarget), or UNLABELED for identical LEDs:
# pbvs then matches the points to the model itself.
int32 id
float64 u
float64 v
