"""Training graspsim's built-in networks on a graspsim dataset (`graspsim train`).

samples: dataset scenes -> augmented samples (the inference crop and normalisation, targets from rectangles)
-> batches; settings: what a run is asked (TrainSettings); data: its splits and sample sources; checkpoints:
last.pt, --resume and a finished stage read back; log: the loss log and curve; interrupt: Ctrl-C; trainer: the
loop composing them (TrainingRun, train).  A network's loss, optimiser and batch come from its TrainingRecipe
(graspsim.registry), which its policy package registers; nothing here imports a policy package.  Import the
submodules (they import torch): this package's import stays light.
"""
