"""Physics-labelled grasp data: the floating-gripper trial that labels candidate grasps (graspsim.dataset.floating)."""
