import pytest

from align2act.scenario_io import save_scenario
from tests.builders import red_light_scenario, straight_lead_scenario

from .planners_for_tests import register


@pytest.fixture(scope="session")
def short_scenarios(tmp_path_factory):
    """A folder of three short (30-step) scenarios: free road, a stopped lead car, a red light."""
    folder = tmp_path_factory.mktemp("scenarios")
    save_scenario(straight_lead_scenario(lead_gap=300.0, num_iterations=30), folder / "a_free")
    save_scenario(straight_lead_scenario(lead_gap=25.0, num_iterations=30), folder / "b_lead")
    save_scenario(red_light_scenario(num_iterations=30), folder / "c_red")
    return folder


@pytest.fixture(autouse=True)
def test_planners():
    register()
