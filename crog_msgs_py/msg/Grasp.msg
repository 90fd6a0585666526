# A 4-DoF grasp in image space (OCID-VLG convention).
float64 x          # centre column [px]
float64 y          # centre row [px]
float64 angle      # opening-axis angle [rad] in (-pi/2, pi/2]; 0 = horizontal, + = counter-clockwise on screen
float64 width      # gripper opening [px]
float64 height     # jaw size [px]
float64 quality    # predicted grasp quality in [0, 1]
