# skelpipe embodiment config (format: docs/embodiment.md).
# Relative paths resolve against this folder, then each folder of $SKELPIPE_URDF_PATH.
# Two FR3 arms with Shadow hands (24 DoF, five fingers, all 21 keypoints physical). The Shadow
# URDF (dex-urdf; licence labels conflict, see its PROVENANCE) is not bundled: put the folder
# holding shadow_hand/ on $SKELPIPE_URDF_PATH. Shadow *tip frames sit ~6 mm short of the pad; add
# `{link: fftip, offset: [0, 0, 0.006]}` style offsets if wanted.
name: fr3_shadow
robot_type: fr3_shadow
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
    urdf: shadow_hand/shadow_hand_left.urdf
    root_link: forearm
    mount: {xyz: [0.0, 0.0, 0.0], rpy: [0.0, 0.0, -0.785398]}   # T_flange_handroot
    joint_names: [WRJ2, WRJ1, FFJ4, FFJ3, FFJ2, FFJ1, MFJ4, MFJ3, MFJ2, MFJ1, RFJ4, RFJ3, RFJ2, RFJ1, LFJ5, LFJ4, LFJ3, LFJ2, LFJ1, THJ5, THJ4, THJ3, THJ2, THJ1]
    recorded_prefix: left_hand_
    keypoints:
      wrist: palm
      thumb_cmc: thproximal
      thumb_mcp: thmiddle
      thumb_ip: thdistal
      thumb_tip: thtip
      index_mcp: ffproximal
      index_pip: ffmiddle
      index_dip: ffdistal
      index_tip: fftip
      middle_mcp: mfproximal
      middle_pip: mfmiddle
      middle_dip: mfdistal
      middle_tip: mftip
      ring_mcp: rfproximal
      ring_pip: rfmiddle
      ring_dip: rfdistal
      ring_tip: rftip
      little_mcp: lfproximal
      little_pip: lfmiddle
      little_dip: lfdistal
      little_tip: lftip
  right:
    urdf: shadow_hand/shadow_hand_right.urdf
    root_link: forearm
    mount: {xyz: [0.0, 0.0, 0.0], rpy: [0.0, 0.0, -0.785398]}   # T_flange_handroot
    joint_names: [WRJ2, WRJ1, FFJ4, FFJ3, FFJ2, FFJ1, MFJ4, MFJ3, MFJ2, MFJ1, RFJ4, RFJ3, RFJ2, RFJ1, LFJ5, LFJ4, LFJ3, LFJ2, LFJ1, THJ5, THJ4, THJ3, THJ2, THJ1]
    recorded_prefix: right_hand_
    keypoints:
      wrist: palm
      thumb_cmc: thproximal
      thumb_mcp: thmiddle
      thumb_ip: thdistal
      thumb_tip: thtip
      index_mcp: ffproximal
      index_pip: ffmiddle
      index_dip: ffdistal
      index_tip: fftip
      middle_mcp: mfproximal
      middle_pip: mfmiddle
      middle_dip: mfdistal
      middle_tip: mftip
      ring_mcp: rfproximal
      ring_pip: rfmiddle
      ring_dip: rfdistal
      ring_tip: rftip
      little_mcp: lfproximal
      little_pip: lfmiddle
      little_dip: lfdistal
      little_tip: lftip
joint_state_topics: [/joint_states]
camera:
  image_topic: /camera/color/image_raw/compressed
  info_topic: /camera/color/camera_info
  extrinsics: {tf: {parent: base, child: camera_color_optical_frame}}
actions:
  layout: ee_pose          # per side: 3 + 6 + 24 = 33
  source: observed
  horizon: 1
