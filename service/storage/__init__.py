"""Storage: SQLAlchemy models, engines, array codecs and the repository functions (see docs/storage.md)."""
