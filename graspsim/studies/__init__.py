"""Studies built on the protocol core: benchmarks of the pipeline's speed (bench), the CI gate's paired test
against a baseline (check), light-level sweeps (sweep), spoiled-oracle sensitivity curves (sensitivity), filmed
attempts (video_capture) and the frames of one attempt (inspect).  The core (graspsim.protocol) imports none of
them."""
