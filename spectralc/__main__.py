from .cli import main

if __name__ == "__main__":
    main(prog_name="spectralc")  # not "python -m spectralc" in usage lines and messages
