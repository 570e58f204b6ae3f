"""Builds amp-serve: the amp.v1 messages (with type stubs) and gRPC stubs are generated from the
repository's proto/ into the built package, as the top-level package `amp.v1`."""

import pathlib

from setuptools import setup
from setuptools.command.build_py import build_py

HERE = pathlib.Path(__file__).resolve().parent
PROTO = HERE.parent.parent / "proto"
FILES = ["amp/v1/scene.proto", "amp/v1/prediction.proto", "amp/v1/service.proto"]


class BuildWithProtos(build_py):
    """build_py, then protoc over the API's protos into the build directory."""

    def run(self):
        super().run()
        import grpc_tools
        from grpc_tools import protoc

        out = pathlib.Path(self.build_lib)
        well_known = pathlib.Path(grpc_tools.__file__).parent / "_proto"
        args = [
            "grpc_tools.protoc",
            f"-I{PROTO}",
            f"-I{well_known}",
            f"--python_out={out}",
            f"--pyi_out={out}",
            f"--grpc_python_out={out}",
            *FILES,
        ]
        if protoc.main(args) != 0:
            raise RuntimeError(f"protoc failed on {FILES} under {PROTO}")
        for package in (out / "amp", out / "amp" / "v1"):
            (package / "__init__.py").touch()


setup(cmdclass={"build_py": BuildWithProtos})
