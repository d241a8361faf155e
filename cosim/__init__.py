"""mtjsim's user-facing layer: the ``mtjsim`` command line and what it composes."""
