# Included right after llama.cpp's own project() call (via CMAKE_PROJECT_llama.cpp_INCLUDE, see
# the Makefile). llama-cpp-python forces LLAMA_BUILD_COMMON=ON in the CMake cache, but its Python
# bindings load only libllama and libggml*: the "common" library (chat parsers, jinja, ...) is
# half of the compile time and never used. A normal variable shadows the cache entry (policy
# CMP0077), so llama.cpp skips that library.
set(LLAMA_BUILD_COMMON OFF)
