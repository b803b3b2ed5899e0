"""Statistical studies of the controllers on the free-flying camera (pure numpy)."""
