"""The offline build: compile the problem family with cvxpy and write the cache file."""
