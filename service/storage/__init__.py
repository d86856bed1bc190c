"""Storage: SQLAlchemy models, engines, array codecs; `repository` and `generations` write, `reads` reads
(see docs/storage.md)."""
