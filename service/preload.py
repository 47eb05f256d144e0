"""What the workers' fork server imports before it forks any worker: the task code, and every
compiled kernel loaded once (``sdf.warm``), so that each worker starts with them in memory and a
worker's first request costs no more than its second."""

from __future__ import annotations

import service.tasks  # noqa: F401  (numpy, scipy, skimage, sdf)
from sdf.warm import warm

warm()
