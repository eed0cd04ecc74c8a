# skelpipe embodiment config (format: docs/embodiment.md).
# Relative paths resolve against this folder, then each folder of $SKELPIPE_URDF_PATH.
# Two FR3 arms with Allegro hands (16 DoF, four fingers). The little finger does not exist:
# its four keypoints are written invalid, never invented. Allegro URDFs (BSD) are bundled.
name: fr3_allegro
robot_type: fr3_allegro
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
    urdf: urdf/allegro_hand_left.urdf
    root_link: base_link
    mount: {xyz: [0.0, 0.0, 0.0], rpy: [0.0, 0.0, -0.785398]}   # T_flange_handroot
    joint_names: [joint_0.0, joint_1.0, joint_2.0, joint_3.0, joint_4.0, joint_5.0, joint_6.0, joint_7.0, joint_8.0, joint_9.0, joint_10.0, joint_11.0, joint_12.0, joint_13.0, joint_14.0, joint_15.0]
    recorded_prefix: left_hand_
    keypoints:
      wrist: wrist
      thumb_cmc: link_12.0
      thumb_mcp: link_14.0
      thumb_ip: link_15.0
      thumb_tip: link_15.0_tip
      index_mcp: link_1.0
      index_pip: link_2.0
      index_dip: link_3.0
      index_tip: link_3.0_tip
      middle_mcp: link_5.0
      middle_pip: link_6.0
      middle_dip: link_7.0
      middle_tip: link_7.0_tip
      ring_mcp: link_9.0
      ring_pip: link_10.0
      ring_dip: link_11.0
      ring_tip: link_11.0_tip
      little_mcp: missing
      little_pip: missing
      little_dip: missing
      little_tip: missing
  right:
    urdf: urdf/allegro_hand_right.urdf
    root_link: base_link
    mount: {xyz: [0.0, 0.0, 0.0], rpy: [0.0, 0.0, -0.785398]}   # T_flange_handroot
    joint_names: [joint_0.0, joint_1.0, joint_2.0, joint_3.0, joint_4.0, joint_5.0, joint_6.0, joint_7.0, joint_8.0, joint_9.0, joint_10.0, joint_11.0, joint_12.0, joint_13.0, joint_14.0, joint_15.0]
    recorded_prefix: right_hand_
    keypoints:
      wrist: wrist
      thumb_cmc: link_12.0
      thumb_mcp: link_14.0
      thumb_ip: link_15.0
      thumb_tip: link_15.0_tip
      index_mcp: link_1.0
      index_pip: link_2.0
      index_dip: link_3.0
      index_tip: link_3.0_tip
      middle_mcp: link_5.0
      middle_pip: link_6.0
      middle_dip: link_7.0
      middle_tip: link_7.0_tip
      ring_mcp: link_9.0
      ring_pip: link_10.0
      ring_dip: link_11.0
      ring_tip: link_11.0_tip
      little_mcp: missing
      little_pip: missing
      little_dip: missing
      little_tip: missing
joint_state_topics: [/joint_states]
camera:
  image_topic: /camera/color/image_raw/compressed
  info_topic: /camera/color/camera_info
  extrinsics: {tf: {parent: base, child: camera_color_optical_frame}}
actions:
  layout: ee_pose          # per side: 3 + 6 + 16 = 25
  source: observed
  horizon: 1
