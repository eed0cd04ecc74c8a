# skelpipe embodiment config (format: docs/embodiment.md).
# Relative paths resolve against this folder, then each folder of $SKELPIPE_URDF_PATH.
# Two FR3 arms with Inspire hands (6 actuated + 6 coupled joints each, expanded from the URDF
# <mimic> tags). Actions: per arm 7 arm joints + 12 hand joints incl. coupled = 38-D (the paper's
# simulation actions). The Inspire URDF (dex-urdf, CC BY-NC-SA 4.0) is not bundled: put the folder
# holding inspire_hand/ on $SKELPIPE_URDF_PATH (tests use ../shared/data/urdf).
# Recorded hand joints are prefixed left_hand_ / right_hand_ (both URDFs use the same names).
name: fr3_inspire
robot_type: fr3_inspire
base_frame: base
arms:
  left:
    urdf: urdf/fr3.urdf
    base_pose: {xyz: [0.0, 0.35, 0.0], rpy: [0.0, 0.0, 0.0]}   # T_base_armroot, metres / radians
    flange_link: fr3_link8
    joint_names: [fr3_joint1, fr3_joint2, fr3_joint3, fr3_joint4, fr3_joint5, fr3_joint6, fr3_joint7]
    recorded_prefix: left_
  right:
    urdf: urdf/fr3.urdf
    base_pose: {xyz: [0.0, -0.35, 0.0], rpy: [0.0, 0.0, 0.0]}
    flange_link: fr3_link8
    joint_names: [fr3_joint1, fr3_joint2, fr3_joint3, fr3_joint4, fr3_joint5, fr3_joint6, fr3_joint7]
    recorded_prefix: right_
hands:
  left:
    urdf: inspire_hand/inspire_hand_left.urdf
    root_link: hand_base_link
    mount: {xyz: [0.0, 0.0, 0.0], rpy: [0.0, 0.0, -0.785398]}   # T_flange_handroot
    joint_names: [thumb_proximal_yaw_joint, thumb_proximal_pitch_joint, index_proximal_joint, middle_proximal_joint, ring_proximal_joint, pinky_proximal_joint]
    recorded_prefix: left_hand_
    keypoints:
      wrist: hand_base_link
      thumb_cmc: thumb_proximal
      thumb_mcp: thumb_intermediate
      thumb_ip: thumb_distal
      thumb_tip: thumb_tip
      index_mcp: index_proximal
      index_pip: index_intermediate
      index_dip: {lerp: [index_intermediate, index_tip], fraction: 0.55}
      index_tip: index_tip
      middle_mcp: middle_proximal
      middle_pip: middle_intermediate
      middle_dip: {lerp: [middle_intermediate, middle_tip], fraction: 0.55}
      middle_tip: middle_tip
      ring_mcp: ring_proximal
      ring_pip: ring_intermediate
      ring_dip: {lerp: [ring_intermediate, ring_tip], fraction: 0.55}
      ring_tip: ring_tip
      little_mcp: pinky_proximal
      little_pip: pinky_intermediate
      little_dip: {lerp: [pinky_intermediate, pinky_tip], fraction: 0.55}
      little_tip: pinky_tip
  right:
    urdf: inspire_hand/inspire_hand_right.urdf
    root_link: hand_base_link
    mount: {xyz: [0.0, 0.0, 0.0], rpy: [0.0, 0.0, -0.785398]}   # T_flange_handroot
    joint_names: [thumb_proximal_yaw_joint, thumb_proximal_pitch_joint, index_proximal_joint, middle_proximal_joint, ring_proximal_joint, pinky_proximal_joint]
    recorded_prefix: right_hand_
    keypoints:
      wrist: hand_base_link
      thumb_cmc: thumb_proximal
      thumb_mcp: thumb_intermediate
      thumb_ip: thumb_distal
      thumb_tip: thumb_tip
      index_mcp: index_proximal
      index_pip: index_intermediate
      index_dip: {lerp: [index_intermediate, index_tip], fraction: 0.55}
      index_tip: index_tip
      middle_mcp: middle_proximal
      middle_pip: middle_intermediate
      middle_dip: {lerp: [middle_intermediate, middle_tip], fraction: 0.55}
      middle_tip: middle_tip
      ring_mcp: ring_proximal
      ring_pip: ring_intermediate
      ring_dip: {lerp: [ring_intermediate, ring_tip], fraction: 0.55}
      ring_tip: ring_tip
      little_mcp: pinky_proximal
      little_pip: pinky_intermediate
      little_dip: {lerp: [pinky_intermediate, pinky_tip], fraction: 0.55}
      little_tip: pinky_tip
joint_state_topics: [/joint_states]
camera:
  image_topic: /camera/color/image_raw/compressed
  info_topic: /camera/color/camera_info
  extrinsics: {tf: {parent: base, child: camera_color_optical_frame}}
actions:
  layout: joints
  source: observed
  horizon: 1
