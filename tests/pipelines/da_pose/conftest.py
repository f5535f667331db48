import pytest

from hoikit.pipelines.da_pose import DAPoseConfig, RandomHOIDataset, collate


@pytest.fixture(scope="module")
def tiny_cfg():
    return DAPoseConfig()


@pytest.fixture(scope="module")
def tiny_data():
    return RandomHOIDataset(8, 64, seed=3)


@pytest.fixture()
def tiny_batch(tiny_data):
    return collate([tiny_data[i] for i in range(6)])  # domains 0, 1, 2, 0, 1, 2

