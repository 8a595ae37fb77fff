"""Click command groups, one module per pipeline stage; `selforacle.cli` loads them lazily."""
