#pragma once
// Simulation box: periodic in x (flow) and y, open in z (normal to the base).
#include <cmath>

namespace plugflow {

struct Box {
  double lx = 40.0;  // periodic length along the flow, d
  double ly = 10.0;  // periodic length across the flow, d

  // Minimum-image separation along a periodic axis. Written so that
  // image(-d) == -image(d) bitwise, which keeps pair forces antisymmetric.
  static double image(double d, double length) { return d - length * std::nearbyint(d / length); }
  double image_x(double dx) const { return image(dx, lx); }
  double image_y(double dy) const { return image(dy, ly); }
  // The same for |d| < 1.5 length (grains wrapped into the box at each list
  // build, moved less than the skin since): one compare, no rounding call.
  // Also antisymmetric bitwise; equal to image() except at |d| = length/2
  // exactly, where either image is the nearest.
  // On doubles or on simd8::V (eight lanes, the force kernel).
  template <class T>
  static T image_near(T d, double length) {
    const double half = 0.5 * length;
    return image_near(d, length, half, -half);
  }
  // The same with length, length / 2 and -length / 2 given (the force
  // kernel holds them as vectors, PeriodicAxis).
  template <class T, class L>
  static T image_near(T d, L length, L half, L neg_half) {
    return d > half ? d - length : (d < neg_half ? d + length : d);
  }
  double image_near_x(double dx) const { return image_near(dx, lx); }
  double image_near_y(double dy) const { return image_near(dy, ly); }

  // Brings a coordinate back into [0, length); returns the image shift applied.
  static int wrap(double& x, double length) {
    const double shift = std::floor(x / length);
    if (shift == 0.0) return 0;
    x -= shift * length;
    if (x >= length) x -= length;  // floor rounding at the upper edge
    if (x < 0.0) x += length;
    return static_cast<int>(shift);
  }
};

}  // namespace plugflow
