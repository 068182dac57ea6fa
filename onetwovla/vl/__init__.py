"""Synthetic embodied-reasoning vision-language data for co-training (paper Sec. 3.3): random
tabletop layouts from the object catalogue rendered by the simulator (:mod:`onetwovla.vl.scene`),
instruction-reasoning pairs in the paper's proportions (:mod:`onetwovla.vl.text`), fisheye and
composited-gripper augmentations (:mod:`onetwovla.vl.augment`), the generator and its shard-set
storage (:mod:`onetwovla.vl.generator`), and LeRobot export next to robot demonstrations
(:mod:`onetwovla.vl.export`)."""
