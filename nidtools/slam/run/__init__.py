"""A ``nid slam`` call: files in and out (:mod:`.pipeline`), ``ckpt.pt``
(:mod:`.checkpoint`), the realtime pace (:mod:`.pace`) and frame observers
(:mod:`.observers`)."""
