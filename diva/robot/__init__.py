"""Running a model on a robot's camera: the live loop (:mod:`~diva.robot.live`)."""
