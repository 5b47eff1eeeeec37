// TinyGLTF's implementation for the fuzz build (scripts/fuzz), compiled with the sanitizers; the
// product links Debian's libtinygltf instead. Images are never decoded by meshattn (its image
// loader skips them), so stb_image is left out (scripts/fuzz defines TINYGLTF_NO_STB_IMAGE and
// TINYGLTF_NO_STB_IMAGE_WRITE for every file of the fuzz build).
#define TINYGLTF_IMPLEMENTATION
#define TINYGLTF_NO_EXTERNAL_IMAGE
#include <tiny_gltf.h>
