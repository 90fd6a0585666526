# The simulated cell shared by the dataset generator, the arm node and the executor's defaults.
# World frame: origin at the centre of the table top, z up, x to the right as seen from the
# camera, y away from the camera (towards the far edge). Units: metres, radians.
table:
  size: [1.40, 0.90, 0.05]        # x, y, thickness; top surface at z = 0
  color: [0.62, 0.52, 0.42, 1.0]
workspace:                         # where objects are dropped
  isolated: {x: [-0.26, 0.26], y: [-0.17, 0.17]}
  cluttered: {x: [-0.14, 0.14], y: [-0.11, 0.11]}
camera:                            # Kinect-like RGB-D, pinhole, registered depth
  width: 640
  height: 480
  fx: 525.0
  fy: 525.0
  cx: 319.5
  cy: 239.5
  near: 0.1
  far: 3.0
  eye: [0.0, -0.24, 0.60]          # optical centre in world (workspace fills the image)
  target: [0.0, 0.02, 0.0]         # point on the optical axis
  up: [0.0, 1.0, 0.0]              # world direction that appears as image "up"
  frame_id: camera_color_optical_frame
arms:
  left:
    base_xyz: [-0.62, 0.0, 0.0]
    base_yaw: 0.0                  # base_link x+ points towards +x (table centre)
    container_xyz: [-0.50, 0.34, 0.0]
  right:
    base_xyz: [0.62, 0.0, 0.0]
    base_yaw: 3.141592653589793
    container_xyz: [0.50, 0.34, 0.0]
container:
  inner_size: [0.20, 0.16, 0.08]   # open box, walls outside this footprint
  wall: 0.01
  color: [0.25, 0.35, 0.55, 1.0]
