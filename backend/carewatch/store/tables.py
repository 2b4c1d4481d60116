"""Every domain's tables, imported so that ``Base.metadata`` is complete.

Foreign keys name tables of other domains (``patients.id``); SQLAlchemy
resolves them in the shared metadata when it orders a flush or emits DDL, so
a process must have imported every table first: :class:`~carewatch.store.db.Database`
and the migrations do it through this module.
"""

from carewatch.accounts import models as accounts_models
from carewatch.alerts import models as alerts_models
from carewatch.calibration import models as calibration_models
from carewatch.devices import models as devices_models
from carewatch.ingest import models as ingest_models
from carewatch.limits import models as limits_models
from carewatch.patients import models as patients_models
from carewatch.store.models import Base
from carewatch.webhooks import models as webhooks_models
from carewatch.windows import models as windows_models
from carewatch.worker import models as worker_models

DOMAINS = (
    accounts_models,
    alerts_models,
    calibration_models,
    devices_models,
    ingest_models,
    limits_models,
    patients_models,
    webhooks_models,
    windows_models,
    worker_models,
)
metadata = Base.metadata
