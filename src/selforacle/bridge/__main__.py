"""`python -m selforacle.bridge ...`: the same as `selforacle drive ...`."""

from selforacle.commands.bridge import drive

if __name__ == "__main__":
    drive(prog_name="python -m selforacle.bridge")
