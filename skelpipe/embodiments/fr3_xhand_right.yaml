# skelpipe embodiment config (format: docs/embodiment.md).
# Relative paths resolve against this folder, then each folder of $SKELPIPE_URDF_PATH.
# One arm of the paper's platform: the right Franka FR3 with its RobotEra XHand1 stand-in, as in
# fr3_xhand.yaml but without the left arm and hand: the left hand's keypoints are invalid (as in a
# one-handed human video) and the actions are the right arm's 21. The transfer benchmark's robot.
name: fr3_xhand_right
robot_type: fr3_xhand_right
base_frame: base
arms:
  right:
    urdf: urdf/fr3.urdf
    base_pose: {xyz: [0.0, -0.35, 0.0], rpy: [0.0, 0.0, 0.0]}
    flange_link: fr3_link8
    joint_names: [fr3_joint1, fr3_joint2, fr3_joint3, fr3_joint4, fr3_joint5, fr3_joint6, fr3_joint7]
    recorded_prefix: right_
hands:
  right:
    urdf: urdf/xhand_standin_right.urdf
    root_link: right_hand_link
    mount: {xyz: [0.0, 0.0, 0.0], rpy: [0.0, 0.0, -0.785398]}   # T_flange_handroot
    joint_names: [right_hand_thumb_bend_joint, right_hand_thumb_rota_joint1, right_hand_thumb_rota_joint2, right_hand_index_bend_joint, right_hand_index_joint1, right_hand_index_joint2, right_hand_mid_joint1, right_hand_mid_joint2, right_hand_ring_joint1, right_hand_ring_joint2, right_hand_pinky_joint1, right_hand_pinky_joint2]
    recorded_prefix: ""
    keypoints:
      wrist: right_hand_link
      thumb_cmc: right_hand_thumb_rota_link1
      thumb_mcp: right_hand_thumb_rota_link2
      thumb_ip: {lerp: [right_hand_thumb_rota_link2, right_hand_thumb_rota_tip], fraction: 0.55}
      thumb_tip: right_hand_thumb_rota_tip
      index_mcp: right_hand_index_rota_link1
      index_pip: right_hand_index_rota_link2
      index_dip: {lerp: [right_hand_index_rota_link2, right_hand_index_rota_tip], fraction: 0.55}
      index_tip: right_hand_index_rota_tip
      middle_mcp: right_hand_mid_link1
      middle_pip: right_hand_mid_link2
      middle_dip: {lerp: [right_hand_mid_link2, right_hand_mid_tip], fraction: 0.55}
      middle_tip: right_hand_mid_tip
      ring_mcp: right_hand_ring_link1
      ring_pip: right_hand_ring_link2
      ring_dip: {lerp: [right_hand_ring_link2, right_hand_ring_tip], fraction: 0.55}
      ring_tip: right_hand_ring_tip
      little_mcp: right_hand_pinky_link1
      little_pip: right_hand_pinky_link2
      little_dip: {lerp: [right_hand_pinky_link2, right_hand_pinky_tip], fraction: 0.55}
      little_tip: right_hand_pinky_tip
joint_state_topics: [/arm/joint_states, /hand/joint_states]
tf_topics: [/tf]
tf_static_topics: [/tf_static]
camera:
  image_topic: /camera/color/image_raw/compressed
  info_topic: /camera/color/camera_info
  extrinsics: {tf: {parent: base, child: camera_color_optical_frame}}
actions:
  layout: ee_pose          # ee xyz (3) + 6-D rotation (6) + 12 hand joints = 21-D
  source: observed         # the synchronised state `horizon` frames later
  horizon: 1
  ee_frame: hand_root
sync:
  max_gap_periods: 3
  clock: auto
