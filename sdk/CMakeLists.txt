# sdk/: the client libraries. So far the Python package (sdk/python).
add_subdirectory(python)
