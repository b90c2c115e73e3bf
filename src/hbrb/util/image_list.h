// The one image lister: which files are images, and in what order a folder's
// images come. Training (local and over the network), evaluation and loop
// detection all list through it, so one folder always gives one frame list.
#pragma once

#include <string>
#include <vector>

namespace hbrb {

// The image extensions accepted (compared case-insensitively), for messages.
inline constexpr const char* kImageExtensionList =
    ".jpg .jpeg .png .bmp .tif .tiff .pgm .ppm .webp";

// True when the file name ends in one of kImageExtensionList.
bool IsImageFile(const std::string& path);

// Natural order: runs of digits compare by value (leading zeros ignored, a
// shorter equal-valued run first), everything else byte by byte, so "9.png"
// comes before "10.png". A strict weak order.
bool NaturalLess(const std::string& a, const std::string& b);

// Expands image sources into image paths. A folder gives its image files,
// recursively, in natural order of their paths; an image file gives itself;
// any other file is a list, one path per line (blank lines and lines starting
// with '#' skipped, relative paths taken from the list's folder), kept in its
// order. Throws Error (kNotFound) for a missing source, a folder without
// images or an empty list, and Error (kIo) for a folder or list that cannot be
// read.
std::vector<std::string> ListImages(const std::vector<std::string>& sources);

}  // namespace hbrb
