"""A stand-in for the part of Ray's API that the Ray executor uses (tests run without a Ray cluster)."""


class FakeRay:
    """The part of Ray's API the executor uses, running each task at once in this process."""

    def __init__(self):
        self.address = "unset"
        self.remote_options = None

    def is_initialized(self):
        return self.address != "unset"

    def init(self, address=None, **kwargs):
        self.address = address

    def remote(self, **options):
        self.remote_options = options

        def wrap(func):
            class Task:
                @staticmethod
                def remote(*args):
                    try:
                        return ("ok", func(*args))
                    except Exception as exc:  # Ray stores the failure in the object ref
                        return ("error", exc)
            return Task
        return wrap

    def wait(self, refs, num_returns=1):
        return refs[:num_returns], refs[num_returns:]

    def get(self, refs):
        out = []
        for status, value in refs:
            if status == "error":
                raise value
            out.append(value)
        return out
