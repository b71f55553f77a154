"""The keyframes and what ties them: the keyframe record and its rules
(:mod:`.keyframes`), the tracking graph of keyframes and frames hanging from them
(:mod:`.keyframe_graph`), the pose graph (:mod:`.posegraph`) and the bundle adjustment
on ORB landmarks (:mod:`.bundle`)."""
