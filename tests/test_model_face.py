"""The tests' check of the TrajectoryModel face by behaviour (conftest.assert_trajectory_model)."""

import pytest

from .conftest import (BiasedModel, ChaoticFlight, FixedFlight, RangesOnlyModel, SpyModel, StandInModel,
                       VacuumModel, assert_trajectory_model)


@pytest.mark.parametrize("model", [StandInModel(), FixedFlight(), ChaoticFlight(), VacuumModel(), SpyModel(),
                                   BiasedModel(FixedFlight()), RangesOnlyModel()], ids=lambda m: type(m).__name__)
def test_every_stand_in_has_the_face(model):
    assert_trajectory_model(model)


def test_a_missing_or_uncallable_method_is_named():
    class NoDescribe:
        def impact(self, *a):
            pass

        def impact_arrays(self, *a):
            pass

        ranges = {}

    with pytest.raises(AssertionError, match=r"NoDescribe lacks the TrajectoryModel method\(s\) \['ranges', "
                                             r"'describe'\]"):
        assert_trajectory_model(NoDescribe())


def test_bad_answers_are_named():
    class Inverted(StandInModel):
        def ranges(self):
            return {"d": (1e-3, 2e-4)}

    class UnknownAxis(StandInModel):
        def ranges(self):
            return {"height": (0, 1)}

    class Nameless(StandInModel):
        def describe(self):
            return {"database": "x.nc"}

    class NotStrings(StandInModel):
        def describe(self):
            return {"trajectory_model": "x", "n": 3}

    for model, fragment in [(Inverted(), r"Inverted.ranges\(\)\['d'\] = \(0.001, 0.0002\): low > high"),
                            (UnknownAxis(), r"UnknownAxis.ranges\(\) = .*not a dict of axes"),
                            (Nameless(), r"Nameless.describe\(\) does not name the model"),
                            (NotStrings(), r"NotStrings.describe\(\) = .*not flat string attributes")]:
        with pytest.raises(AssertionError, match=fragment):
            assert_trajectory_model(model)
