import numpy as np
import pytest
from hypothesis import settings

# The suite is deterministic: hypothesis draws the same examples on every run (a flaky CI helps
# nobody). `pytest --hypothesis-profile=explore` draws fresh ones, and more of them, to hunt.
settings.register_profile("ci", derandomize=True, database=None)
settings.register_profile("explore", derandomize=False)
settings.load_profile("ci")

# Sec. V of the paper (agent k here is agent k+1 there)
PAPER_R = np.array([[6, 0, 0], [0, 0, 6], [0, 6, 0], [0, -6, 0], [-6, 0, 6], [-6, 6, 0], [-6, -6, 0]], float)
PAPER_NB = {4: [0, 1, 2, 3], 5: [0, 2, 3], 6: [2, 3, 5]}
PAPER_W = {4: [2, -2, -1, -1], 5: [-2, 3, 1], 6: [1, -1, -1]}
PAPER_OFL = np.array([[-2, 2, 1, 1], [2, 0, -3, -1], [0, 0, -1, 1]], float)
PAPER_OFF = np.array([[-2, 0, 0], [0, 2, 0], [0, 1, -1]], float)


@pytest.fixture
def paper_fm():
    from swarm.planning.formation import follower_matrix
    return follower_matrix(PAPER_R, PAPER_NB, [0, 1, 2, 3])
