// ViSP's vpDot2 on pbvs's LED images, for peers/compare_detectors.py.
//
// Reads a list file whose first line is "<n> <precision> <gray_min> <mode>" and whose next lines
// are PGM (P5, 8-bit) paths, one per image; seeds (u v, ViSP's pixel-centre convention) follow on
// stdin. Mode `track`: n seeds, those of the first image; each dot is initialised there and
// tracked through the rest, as a vpDot2 user would. Mode `seed`: n seeds per image; each dot is
// initialised afresh in every image at its seed, which measures vpDot2's centre of gravity
// without its tracking. `precision` is vpDot2's grey-level precision (used when gray_min is 0); a
// positive gray_min sets the threshold instead. Writes one line per image and dot:
// "frame dot u v ok" (the centre of gravity, ViSP's convention) and one line per image
// "time frame microseconds" for all n dots.
//
// Build: g++ -O2 -std=c++17 -I/usr/include/x86_64-linux-gnu visp_dot2.cpp -lvisp_blob -lvisp_core

#include <chrono>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <string>
#include <vector>

#include <visp3/blob/vpDot2.h>
#include <visp3/core/vpImage.h>
#include <visp3/core/vpImagePoint.h>

static bool read_pgm(const std::string &path, vpImage<unsigned char> &image) {
  std::ifstream in(path, std::ios::binary);
  std::string magic;
  unsigned int w = 0, h = 0, maxval = 0;
  in >> magic >> w >> h >> maxval;
  if (!in || magic != "P5" || maxval != 255 || w == 0 || h == 0) return false;
  in.get();
  image.resize(h, w);
  in.read(reinterpret_cast<char *>(image.bitmap), static_cast<std::streamsize>(w) * h);
  return static_cast<bool>(in);
}

int main(int argc, char **argv) {
  if (argc != 2) {
    std::cerr << "usage: visp_dot2 LIST < seeds\n";
    return 2;
  }
  std::ifstream list(argv[1]);
  unsigned int n = 0, gray_min = 0;
  double precision = 0.8;
  std::string mode;
  list >> n >> precision >> gray_min >> mode;
  const bool reseed = mode == "seed";
  if (!reseed && mode != "track") {
    std::cerr << "visp_dot2: mode is track or seed, not " << mode << "\n";
    return 2;
  }
  std::vector<std::string> paths;
  for (std::string p; list >> p;) paths.push_back(p);
  std::vector<vpImagePoint> seeds(reseed ? n * paths.size() : n);
  for (auto &s : seeds) {
    double u, v;
    std::cin >> u >> v;
    s.set_uv(u, v);
  }
  if (paths.empty() || !std::cin) {
    std::cerr << "visp_dot2: no images or seeds\n";
    return 2;
  }
  vpImage<unsigned char> image;
  std::vector<vpDot2> dots(n);
  std::vector<bool> alive(n, true);
  for (size_t f = 0; f < paths.size(); ++f) {
    if (!read_pgm(paths[f], image)) {
      std::cerr << "visp_dot2: cannot read " << paths[f] << "\n";
      return 1;
    }
    auto start = std::chrono::steady_clock::now();
    for (unsigned int i = 0; i < n; ++i) {
      if (reseed) {
        dots[i] = vpDot2();
        alive[i] = true;
      }
      if (!alive[i]) continue;
      try {
        if (f == 0 || reseed) {
          const vpImagePoint &seed = seeds[reseed ? f * n + i : i];
          dots[i].setGraphics(false);
          dots[i].setEllipsoidShapePrecision(0.0); // a few-pixel spot is not an ellipse to test
          if (gray_min > 0) {
            dots[i].initTracking(image, seed, gray_min, 255);
          } else {
            dots[i].setGrayLevelPrecision(precision);
            dots[i].initTracking(image, seed);
          }
        } else {
          dots[i].track(image);
        }
      } catch (...) {
        alive[i] = false;
      }
    }
    auto us = std::chrono::duration<double, std::micro>(std::chrono::steady_clock::now() - start).count();
    for (unsigned int i = 0; i < n; ++i) {
      vpImagePoint c = dots[i].getCog();
      std::printf("%zu %u %.6f %.6f %d\n", f, i, c.get_u(), c.get_v(), alive[i] ? 1 : 0);
    }
    std::printf("time %zu %.3f\n", f, us);
  }
  return 0;
}
