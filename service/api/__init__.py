"""The REST API (FastAPI): dependencies, schemas, routes per resource; assembled by `service.main`."""
