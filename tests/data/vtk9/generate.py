#!/usr/bin/python3
"""Write the VTK 9 fixtures of the readers' tests with VTK itself (Debian's
python3-vtk9): one small open tube (radius 1, length 6, along x; triangles),
saved the four ways VTK 9 writes a surface that 3D Slicer and ParaView users
bring. Run from this folder: `/usr/bin/python3 generate.py`."""
import math
import vtk

def tube(n_around=16, n_along=12, radius=1.0, length=6.0):
    pts = vtk.vtkPoints()
    pts.SetDataTypeToDouble()
    for j in range(n_along + 1):
        x = length * j / n_along
        for i in range(n_around):
            a = 2 * math.pi * i / n_around
            pts.InsertNextPoint(x, radius * math.cos(a), radius * math.sin(a))
    polys = vtk.vtkCellArray()
    for j in range(n_along):
        for i in range(n_around):
            a = j * n_around + i
            b = j * n_around + (i + 1) % n_around
            c = a + n_around
            d = b + n_around
            for tri in ((a, b, d), (a, d, c)):
                polys.InsertNextCell(3)
                for v in tri:
                    polys.InsertCellPoint(v)
    pd = vtk.vtkPolyData()
    pd.SetPoints(pts)
    pd.SetPolys(polys)
    return pd

pd = tube()

# legacy 5.1 (VTK 9's default: OFFSETS / CONNECTIVITY), ASCII and binary
for name, binary in (("tube_legacy51_ascii.vtk", False), ("tube_legacy51_binary.vtk", True)):
    w = vtk.vtkPolyDataWriter()
    w.SetInputData(pd)
    w.SetFileName(name)
    if binary:
        w.SetFileTypeToBinary()
    else:
        w.SetFileTypeToASCII()
    w.Write()

# XML PolyData: zlib-compressed appended binary (ParaView's default), and ASCII
w = vtk.vtkXMLPolyDataWriter()
w.SetInputData(pd)
w.SetFileName("tube_zlib.vtp")
w.SetCompressorTypeToZLib()
w.SetDataModeToAppended()
w.Write()

w = vtk.vtkXMLPolyDataWriter()
w.SetInputData(pd)
w.SetFileName("tube_ascii.vtp")
w.SetDataModeToAscii()
w.Write()

# appended base64 with 64-bit headers, uncompressed
w = vtk.vtkXMLPolyDataWriter()
w.SetInputData(pd)
w.SetFileName("tube_appended_b64_uint64.vtp")
w.SetCompressorTypeToNone()
w.SetDataModeToAppended()
w.EncodeAppendedDataOn()
w.SetHeaderTypeToUInt64()
w.Write()

# legacy 4.2 binary, as VTK 9 writes it when asked for the old layout
w = vtk.vtkPolyDataWriter()
w.SetInputData(pd)
w.SetFileName("tube_legacy42_binary.vtk")
w.SetFileTypeToBinary()
w.SetFileVersion(42)
w.Write()

# and binary inline (base64), zlib-compressed
w = vtk.vtkXMLPolyDataWriter()
w.SetInputData(pd)
w.SetFileName("tube_zlib_inline.vtp")
w.SetCompressorTypeToZLib()
w.SetDataModeToBinary()
w.Write()
