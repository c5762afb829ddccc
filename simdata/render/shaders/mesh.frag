#version 330 core
// World shader, fragment stage: Lambert diffuse and Blinn-Phong highlights from the sun
// (with a 4-tap shadow map), street lamps as point lights, headlights as spot lights,
// emissive windows and lamps, all from one 8x8 texture atlas (uv_1 = cell origin).
// Per vertex, `surface` holds (class id / 255, roughness, wet darkening, paint flag). The
// material's metallic factor carries the scene's wetness (0..1), and its base colour is
// the paint of vehicles and clothes (applied where the paint flag is set).
// Uniform names are the ones pyrender's renderer binds.

struct DirectionalLight {
    vec3 color;
    float intensity;
    vec3 direction;
#ifdef DIRECTIONAL_LIGHT_SHADOWS
    sampler2D shadow_map;
    mat4 light_matrix;
#endif
};
struct PointLight {
    vec3 color;
    float intensity;
    vec3 position;
};
struct SpotLight {
    vec3 color;
    float intensity;
    vec3 position;
    vec3 direction;
    float light_angle_scale;
    float light_angle_offset;
};
struct Material {
    vec3 emissive_factor;
    vec4 base_color_factor;
    float metallic_factor;
    float roughness_factor;
#ifdef HAS_BASE_COLOR_TEX
    sampler2D base_color_texture;
#endif
#ifdef HAS_EMISSIVE_TEX
    sampler2D emissive_texture;
#endif
};

uniform Material material;
uniform DirectionalLight directional_lights[MAX_DIRECTIONAL_LIGHTS];
uniform int n_directional_lights;
uniform PointLight point_lights[MAX_POINT_LIGHTS];
uniform int n_point_lights;
uniform SpotLight spot_lights[MAX_SPOT_LIGHTS];
uniform int n_spot_lights;
uniform vec3 cam_pos;
uniform vec3 ambient_light;

in vec3 frag_position;
in vec3 frag_normal;
in vec2 uv_0;
in vec2 uv_1;
flat in vec4 surface;
flat in float lamp_on;
flat in vec3 paint_rgb;
flat in float paint_on;
out vec4 frag_color;

const float ATLAS_CELL = 0.125;
const float CELL_TEXELS = 128.0;  // texels across one atlas cell (simdata.materials.CELL_PX)
const float MAX_LOD = 3.0;        // mip 3: a cell is 16 texels across
const float CELL_MARGIN = 1.0 / 16.0;  // one mip-3 texel

// gamma 2 instead of 2.2: pow() is costly on a software rasteriser, squaring is not
vec3 to_linear(vec3 c) { return c * c; }

#ifdef DIRECTIONAL_LIGHT_SHADOWS
float shadowed(mat4 light_matrix, sampler2D shadow_map, float ndl)
{
    vec4 p = light_matrix * vec4(frag_position, 1.0);
    vec3 c = p.xyz / p.w * 0.5 + 0.5;
    if (c.x < 0.0 || c.x > 1.0 || c.y < 0.0 || c.y > 1.0 || c.z > 1.0) return 0.0;
    float bias = 0.0006 + 0.002 * (1.0 - ndl);
    vec2 texel = 1.0 / vec2(textureSize(shadow_map, 0));
    float s = 0.0;
    s += step(texture(shadow_map, c.xy + texel * vec2(-0.5, -0.5)).r, c.z - bias);
    s += step(texture(shadow_map, c.xy + texel * vec2( 0.5, -0.5)).r, c.z - bias);
    s += step(texture(shadow_map, c.xy + texel * vec2(-0.5,  0.5)).r, c.z - bias);
    s += step(texture(shadow_map, c.xy + texel * vec2( 0.5,  0.5)).r, c.z - bias);
    return s * 0.25;
}
#endif

void main()
{
    // One mip level from the derivatives of the unwrapped uv, so the wrap inside an atlas
    // cell leaves no seam (and textureLod is cheaper than textureGrad on llvmpipe).
    vec2 du = dFdx(uv_0), dv = dFdy(uv_0);
    // Capped, with a margin inside each cell, so filtering never reaches a neighbouring cell.
    float lod = min(0.5 * log2(max(max(dot(du, du), dot(dv, dv)), 1e-12)) + log2(CELL_TEXELS), MAX_LOD);
#ifdef TEXCOORD_1_LOC
    vec2 uv = uv_1 + (CELL_MARGIN + fract(uv_0) * (1.0 - 2.0 * CELL_MARGIN)) * ATLAS_CELL;
#else
    vec2 uv = uv_0;
#endif
    vec4 base = vec4(1.0);
#ifdef HAS_BASE_COLOR_TEX
    base.rgb = to_linear(textureLod(material.base_color_texture, uv, lod).rgb);
#endif
    if (surface.a > 0.5 && surface.a < 1.5) {
        base.rgb *= paint_on > 0.5 ? paint_rgb : material.base_color_factor.rgb;
    }
    float wet = clamp(material.metallic_factor, 0.0, 1.0) * step(0.001, surface.b);
    base.rgb *= 1.0 - surface.b * wet;
    vec3 n = normalize(frag_normal);
    if (!gl_FrontFacing) n = -n;
    vec3 v = normalize(cam_pos - frag_position);
    float rough = clamp(mix(surface.g, 0.12, wet), 0.04, 1.0);
    float shininess = mix(300.0, 6.0, rough);
    float spec_weight = (1.0 - rough) * (1.0 - rough);

    // sky light from above, weaker on walls and undersides
    vec3 color = base.rgb * ambient_light * (0.7 + 0.3 * n.z);

    // the sun, the one directional light of a simdata scene (a loop over the lights cost
    // llvmpipe more than the lighting itself)
    vec3 l = -normalize(directional_lights[0].direction);
    float ndl = max(dot(n, l), 0.0);
    if (n_directional_lights > 0 && ndl > 0.0) {
        vec3 radiance = directional_lights[0].color * directional_lights[0].intensity;
        vec3 lit = base.rgb * ndl;
        if (spec_weight > 0.05) {  // only glossy (wet, glass, paint) surfaces pay for highlights
            vec3 h = normalize(l + v);
            lit += spec_weight * pow(max(dot(n, h), 0.0), shininess);
        }
#ifdef DIRECTIONAL_LIGHT_SHADOWS
        lit *= 1.0 - shadowed(directional_lights[0].light_matrix, directional_lights[0].shadow_map, ndl);
#endif
        color += lit * radiance;
    }
    // lamps and headlights: only in the variant for frames that have them lit (compat.hook)
#ifdef LOCAL_LIGHTS
    for (int i = 0; i < n_point_lights; i++) {
        vec3 d = point_lights[i].position - frag_position;
        float dist2 = dot(d, d);
        if (dist2 > 2500.0) continue;
        vec3 l = d * inversesqrt(dist2);
        float ndl = max(dot(n, l), 0.0);
        vec3 h = normalize(l + v);
        float att = point_lights[i].intensity / (1.0 + dist2);
        color += (base.rgb * ndl + spec_weight * pow(max(dot(n, h), 0.0), shininess))
                 * point_lights[i].color * att;
    }
    for (int i = 0; i < n_spot_lights; i++) {
        vec3 d = spot_lights[i].position - frag_position;
        float dist2 = dot(d, d);
        vec3 l = d * inversesqrt(dist2);
        float cone = clamp(dot(spot_lights[i].direction, -l) * spot_lights[i].light_angle_scale
                           + spot_lights[i].light_angle_offset, 0.0, 1.0);
        if (cone <= 0.0) continue;
        float ndl = max(dot(n, l), 0.0);
        vec3 h = normalize(l + v);
        float att = cone * cone * spot_lights[i].intensity / (1.0 + dist2);
        color += (base.rgb * ndl + spec_weight * pow(max(dot(n, h), 0.0), shininess))
                 * spot_lights[i].color * att;
    }
#endif

    // a lit lamp glows with its cell's glow colour
    vec3 emissive = material.emissive_factor + vec3(lamp_on);
#ifdef HAS_EMISSIVE_TEX
    // by day nothing glows: skip the texture fetch (a uniform branch, so it is free)
    if (dot(emissive, emissive) > 0.0) {
        emissive *= to_linear(textureLod(material.emissive_texture, uv, lod).rgb);
    }
#endif
    color += emissive;
    frag_color = vec4(sqrt(clamp(color, 0.0, 1.0)), 1.0);
}
