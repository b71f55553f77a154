"""Tracking: the per-frame tracker (:mod:`.tracker`), its front-ends (:mod:`.frontends`, a
registry), the motion model (:mod:`.motion_model`), motion masks (:mod:`.motion_masks`),
the lost check (:mod:`.lost`), neural pose refinement (:mod:`.neural_tracking`) and what
came of a frame (:mod:`.frame_result`)."""
