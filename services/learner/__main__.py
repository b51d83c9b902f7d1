import sys

from services.common import service_main
from services.learner.service import LearnerService

sys.exit(service_main("learner", LearnerService, threads=lambda run: run.learner.torch_threads))
