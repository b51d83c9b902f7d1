import sys

from services.common import service_main
from services.evaluator.service import EvaluatorService

sys.exit(service_main("evaluator", EvaluatorService, threads=lambda run: run.evaluator.torch_threads))
