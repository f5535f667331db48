# The same single-thread guard as the pipeline tests (many small ops; see its docstring).
from tests.pipelines.conftest import _one_thread  # noqa: F401
