"""The paper's method and nothing else: keypoint features (:mod:`~diva.method.features`),
the value learned from time order (:mod:`~diva.method.ranking`), the transition model
(:mod:`~diva.method.transition`), the controller (:mod:`~diva.method.settings`,
:mod:`~diva.method.controller`), the model and its file (:mod:`~diva.method.model`,
:mod:`~diva.method.model_file`), and the choice of every setting from the logs alone
(:mod:`~diva.method.selection`). It reads frames and their time order; it imports neither
the simulator nor the env."""
