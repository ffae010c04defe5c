# Obstacles of the UR5 cell, in the robot's base frame (base_link), metres.
# Load with: -p collision.objects_file:=ur5_obstacles.yaml (a bare name is also looked up
# in the package's config directory) or set collision.objects_file in config/ur5.yaml.
# Shapes: box (size: full x, y, z), sphere (size: radius), cylinder (size: radius, length
# along its z axis). position: the shape's centre; orientation: quaternion [x, y, z, w].
# Obstacles are grown by collision.padding (default 0.01 m) before checking; the base
# link (fixed to the world) is never checked against them.
obstacles:
  - name: table
    shape: box
    size: [1.6, 1.2, 0.05]
    position: [0.2, 0.0, -0.045]      # top face 2 cm below the base plate
    orientation: [0.0, 0.0, 0.0, 1.0]
  - name: wall
    shape: box
    size: [0.05, 1.2, 1.2]
    position: [-0.45, 0.0, 0.55]      # behind the arm, facing +x
    orientation: [0.0, 0.0, 0.0, 1.0]
