# T_palm_camera: the camera's pose in the palm frame (x_palm = R x_camera + t).
# translation in m; rotation is a unit quaternion, scalar-last (x, y, z, w).
parent_frame: "palm"
child_frame: "camera"
translation: {x: 0.0, y: 0.0, z: 0.4}
rotation: {x: 1.0, y: 0.0, z: 0.0, w: 0.0}
