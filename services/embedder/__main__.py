import sys

from services.common import service_main
from services.embedder.service import EmbedderService

sys.exit(service_main("embedder", EmbedderService, threads=lambda run: run.embedding.torch_threads))
