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
place_camera:                      # fixed depth camera looking down into both containers: the
  width: 256                       # scene camera does not see them, so the executor checks a
  height: 96                       # release on this view (object seen in the container)
  fx: 200.0                        # ~6 mm per pixel on the container floor
  fy: 200.0
  cx: 127.5
  cy: 47.5
  near: 0.1
  far: 3.0
  eye: [0.0, 0.34, 1.25]           # above the containers, higher than any arm at home
  target: [0.0, 0.34, 0.0]
  up: [0.0, 1.0, 0.0]
  frame_id: place_camera_depth_optical_frame

# ---------------------------------------------------------------- the less tidy world
# What changes from scene to scene and how the RGB-D sensor errs. The dataset generator draws
# a new look per scene (camera pose, light, table colour) and sensor noise per image; the arm
# node draws the light and table per /sim/reset_scene and noise per frame, and keeps its
# camera where `camera_pose_seed` mounted it (the executor's camera_extrinsics must be that
# pose, see docs/dataset.md). `crog data generate --clean`, the arm node's `clean` parameter
# and `table_cleaning --clean` turn all of it off: nominal camera, the fixed light below,
# ideal images. Everything is drawn from seeded generators: one seed, one image.
variation:
  camera:                          # jitter of the camera pose around eye/target/up above
    max_shift: 0.02                # m, each world axis uniform in +-max_shift
    max_tilt_deg: 3.0              # deg, rotation about each optical axis uniform in +-this
  light:                           # PyBullet getCameraImage lighting (TinyRenderer)
    nominal:                       # used with --clean (and by World before any variation)
      direction: [0.4, -0.6, 1.0]  # towards the light: above, slightly behind the camera
      ambient: 0.6                 # TinyRenderer's own defaults 0.6 / 0.35 / 0.05
      diffuse: 0.35
      specular: 0.05
      shadow: false
    elevation_deg: [35.0, 85.0]    # light above the table, from any azimuth
    ambient: [0.40, 0.75]          # a dim room to a bright one
    diffuse: [0.25, 0.55]
    specular: [0.0, 0.45]          # matte to glossy highlights
    shadow_probability: 0.5        # cast shadows in half the scenes
  table:
    colors:                        # laminate / wood / grey / white tops (rgb); one per scene
      - [0.62, 0.52, 0.42]
      - [0.78, 0.66, 0.50]
      - [0.45, 0.32, 0.22]
      - [0.55, 0.56, 0.58]
      - [0.85, 0.85, 0.82]
      - [0.32, 0.33, 0.35]
    jitter: 0.05                   # each channel +- uniform, then clipped to [0, 1]
sensor:
  depth:
    # std of the depth error = std_at_1m * z^2 (stereo/structured light: z^2 sigma_d / (f B)).
    # 2 mm at 1 m (0.2 %): a D435-class stereo camera at 0.05-0.08 px subpixel error with
    # f = 525 px and B = 50 mm gives 1.9-3.0 mm; Nguyen et al. 2012 measured 1.9 mm at 1 m for
    # the Kinect. At this cell's 0.55-0.65 m it is 0.6-0.8 mm.
    std_at_1m: 0.002
    quantisation: 0.001            # m: depth is published as uint16 millimetres
    baseline: 0.05                 # m, second view (projector / right imager) along +x:
                                   # occlusion shadows of f B (1/z_near - 1/z_far) px, ~5-10 px
                                   # left of the objects on this table
    edge_jump: 0.01                # m between neighbouring pixels = a depth edge
    edge_dropout: 0.5              # mixed pixels at depth edges dropped with this probability
    dark_luminance: 0.06           # ideal luminance (0..1) under which a surface is too dark
    dark_dropout: 0.5              # for the projected pattern: dropped with this probability
  colour:
    noise_std: 2.5                 # 8-bit levels per pixel and channel (shot + read noise)
    gain: 0.04                     # white balance: each channel scaled by U(0.96, 1.04)
