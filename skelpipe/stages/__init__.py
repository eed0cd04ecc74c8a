"""Pipeline stages: each module holds a frozen Config dataclass and ``run(cfg)``."""
