extrinsics: '20200702'
grasp_id: 2
mano_calib:
- '20200702'
mano_sides:
- right
num_frames: 3
pcd_id: 0
serials:
- '836212060125'
- '839512060362'
ycb_grasp_ind: 1
ycb_ids:
- 2
- 14
