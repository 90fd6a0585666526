# One object of the simulated scene (ground truth of the arm node).
int32 uid              # instance id in the segmentation image
string label           # OCID-style instance label, e.g. cereal_box_1
string category
string instance        # instance name, e.g. corn flakes
string color
string attribute
string shape           # primitive of the body: box, cylinder, sphere, capsule
geometry_msgs/Pose pose    # in the world frame
float64[3] size            # body extents in the object frame [m]
float64[3] aabb_min        # world axis-aligned bounding box [m]
float64[3] aabb_max
