"""A numba cache locator that never finds a writable folder, as on a read-only install."""


class NoCacheFolder:
    @classmethod
    def from_function(cls, py_func, py_file):
        return None
