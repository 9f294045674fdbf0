import graspsim


def test_public_api_names_exist():
    for name in graspsim.__all__:
        assert hasattr(graspsim, name), name


def test_policy_needs_only_the_public_api():
    from graspsim import GraspPrediction, Observation, Policy

    class Fixed:
        def predict(self, obs: Observation) -> GraspPrediction:
            return GraspPrediction(1.0, 2.0, 0.0, 10.0)

    assert isinstance(Fixed(), Policy)
