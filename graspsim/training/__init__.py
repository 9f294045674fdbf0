"""Training graspsim's built-in networks on a graspsim dataset (`graspsim train`).

samples: dataset scenes -> augmented samples (the inference crop and normalisation, targets from rectangles)
-> batches; trainer: the loop, checkpoints, --resume, the loss log and curve.  A network's loss, optimiser
and batch come from its TrainingRecipe (graspsim.registry), which its policy package registers; nothing here
imports a policy package.  Import the submodules (they import torch): this package's import stays light.
"""
