"""Repository-root conftest: makes pytest import ``alignest`` from this checkout
(pytest puts the directory of a root conftest.py on ``sys.path``), whatever
editable install the environment has."""
