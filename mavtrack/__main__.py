import sys

from mavtrack.cli import main

if __name__ == "__main__":  # a spawned child process (fly's recorder) re-imports this module
    sys.exit(main())
