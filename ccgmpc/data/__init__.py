"""The data layer: value types the offline build writes and the online runtime reads.

Certificates, compiled conic problems, the stored design and the artifacts of a
build.  Nothing here imports cvxpy or build-side code.
"""
