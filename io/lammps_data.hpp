#pragma once
// LAMMPS data files, atom_style sphere (SPEC 2, initial.lammps_data).
//
// Reading. Header: the first line is a title (always skipped, as LAMMPS does);
// then "N atoms" (required), "N atom types", "xlo xhi" and "ylo yhi"
// (required), "zlo zhi" (default -0.5 0.5, LAMMPS's default), "xy xz yz"
// (only all-zero tilts are accepted). Other header lines ("N bonds", ...) are
// skipped. "#" starts a comment anywhere; blank lines are ignored. Sections:
//   Atoms [# sphere]   id type diameter density x y z [ix iy iz]
//   Velocities         id vx vy vz wx wy wz      (optional, after Atoms, one per atom)
// and any other section (Masses, Bonds, Pair Coeffs, ...) is skipped up to
// the next line that starts with a letter.
//
// What is stored: id and type as in the file; radius = diameter / 2; mass as
// LAMMPS 29Sep2021 computes it, density * (4.0*MY_PI/3.0 * r*r*r), so mass is
// bit-identical to LAMMPS's rmass (0.9999999999999999 for d = 1, density 6/pi).
// Newer LAMMPS uses the constant MY_4PI3, one ulp larger, and gets 1.0.
// Grains whose type is in frozen_types are frozen.
//
// Coordinates. The engine's periodic axes span [0, lx) x [0, ly); z is open.
// z is stored exactly as in the file, so heights compare directly with the
// code that wrote it. x is first wrapped into [xlo, xhi) the way LAMMPS's
// read_data does it (Domain::remap: add or subtract lx one box at a time,
// counting into the file's ix), then stored as x - xlo in [0, lx), with the
// count in GrainStore::image_x; likewise y. iz is ignored (z is not periodic).
// With xlo = 0, the usual case, x is bitwise what LAMMPS holds after
// read_data, and bitwise the file's x when it lay inside the box (x - 0.0 ==
// x). xlo, ylo, zlo and zhi are returned so that write_lammps_data can be
// given them back. All Atoms lines must have the same column count: LAMMPS
// takes it from the first line and silently drops ix iy iz of longer lines.
//
// Checks, each an InputError naming the file, the line and what was expected:
// unreadable file; missing "atoms", "xlo xhi" or "ylo yhi" header lines;
// xhi <= xlo; a tilted box; lx or ly below 2.2 (or 2.2 largest diameters):
// too small for the minimum image convention; a second Atoms section or one
// for another atom style ("Atoms # full"); Atoms lines with a column count
// other than 7 or 10 or than the first line's, non-numeric or non-finite
// fields, non-integer id, type or image flags, non-positive
// id, type outside 1..N atom types, non-positive diameter or density; a
// duplicate id; more or fewer Atoms lines than the header count; Velocities
// lines with a column count other than 7, for an unknown id or repeated,
// or missing for some atoms; frozen_types entries <= 0 (a type no atom has is
// fine); two grains overlapping by more than overlap_tolerance * min(d_i, d_j)
// (default 2%: settled and flowing states overlap by up to ~0.5%, so this
// passes any physical state and catches misplaced or duplicated grains;
// minimum image in x and y, cell list, O(N)): the message gives both ids,
// the overlap and the line of the later one.
#include <cstdint>
#include <string>
#include <vector>

#include "engine/box.hpp"
#include "engine/grain_store.hpp"

namespace plugflow {

struct LammpsData {
  GrainStore grains;
  Box box;  // lx = xhi - xlo, ly = yhi - ylo
  double xlo = 0, ylo = 0, zlo = 0, zhi = 0;
};

LammpsData read_lammps_data(const std::string& path, const std::vector<std::int32_t>& frozen_types,
                            double overlap_tolerance = 0.02 /* relative to the smaller diameter */);

// Writes a data file that LAMMPS's read_data accepts with atom_style sphere:
// header, "Atoms # sphere" with image flags (image_x, image_y, 0) and
// "Velocities". Types are written as stored (frozen grains keep their type,
// so the input script picks them out by type); "N atom types" is the largest
// type. Every real number is printed with %.17g, x as x + xlo, y as y + ylo,
// xhi = xlo + lx, yhi = ylo + ly. density is chosen so that LAMMPS's (and
// read_lammps_data's) mass formula gives back the stored mass bitwise when
// some double does (always for masses that came from a data file); otherwise
// the closest. So write -> read is bitwise for x, y (when xlo = ylo = 0), z,
// v, w, radius, mass, id, type and frozen (given the same frozen_types).
// zlo..zhi is written as given: LAMMPS with a fixed z boundary drops grains
// outside it, so pass bounds that hold every grain. Throws InputError if the
// file cannot be written.
void write_lammps_data(const std::string& path, const GrainStore& grains, const Box& box, double zlo,
                       double zhi, double xlo = 0.0, double ylo = 0.0);

}  // namespace plugflow
